"""Nothing lost (issue 22, family 1, and its "also" list): outputs and the cache.

Run folders honour the umask, ``--out`` through a link leaves no hidden link behind,
a second writer of one ``--out`` is refused naming the first, a second Ctrl-C during
the write keeps the frames, ``cache --clear`` removes only what the package wrote, and
a closed pipe does not turn a saved run into a failure.
"""

from __future__ import annotations

import json
import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from soapy_pwfs import cli
from soapy_pwfs.runtime.cache import DiskCache, WisdomFile, hash_inputs
from tests.helpers import small

ROOT = Path(__file__).resolve().parents[1]


def _config(tmp_path, frames: int = 20, name: str = "run.yaml") -> str:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(small(loop={"frames": frames, "burn_in_frames": 5})))
    return str(path)


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def test_run_folders_and_their_files_honour_the_umask(tmp_path, capsys):
    out = tmp_path / "shared" / "run"
    old = os.umask(0o027)  # a group-readable project folder
    try:
        assert cli.main(["run", _config(tmp_path), "--out", str(out), "--no-figures"]) == 0
    finally:
        os.umask(old)
    assert _mode(out) == 0o750
    for name in ("summary.json", "config.yaml", "telemetry.npz"):
        assert _mode(out / name) == 0o640, name


def test_out_through_a_link_writes_where_it_points_and_leaves_no_hidden_link(tmp_path, capsys):
    cfg = _config(tmp_path)
    real = tmp_path / "runs" / "first"
    assert cli.main(["run", cfg, "--out", str(real), "--no-figures", "--seed", "1"]) == 0
    link = tmp_path / "latest"
    link.symlink_to(real, target_is_directory=True)
    assert cli.main(["run", cfg, "--out", str(link), "--no-figures", "--seed", "2"]) == 0
    assert link.is_symlink() and link.resolve() == real.resolve()
    assert json.loads((real / "summary.json").read_text())["seed"] == 2
    hidden = [p.name for folder in (tmp_path, real.parent) for p in folder.glob(".*")]
    assert hidden == [], hidden


def _wait_for(path: Path, proc: subprocess.Popen, timeout_s: float = 120.0) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end and proc.poll() is None:
        if path.exists():
            return True
        time.sleep(0.05)
    return path.exists()


@pytest.mark.slow
def test_a_second_writer_of_one_out_is_refused_naming_the_first(tmp_path, capsys):
    # its own file: the second run's must not replace it before the first has read it
    cfg, out = _config(tmp_path, frames=100_000, name="long.yaml"), tmp_path / "run"
    env = {**os.environ, "SOAPY_PWFS_CACHE": os.environ["SOAPY_PWFS_CACHE"]}
    first = subprocess.Popen(
        [sys.executable, "-m", "soapy_pwfs", "run", cfg, "--out", str(out), "--no-figures"],
        cwd=ROOT,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        # the first run holds the lock from before its set-up to the end of its write
        assert _wait_for(tmp_path / ".run.lock", first), "the first run took no lock"
        status = cli.main(["run", _config(tmp_path), "--out", str(out), "--no-figures"])
        err = capsys.readouterr().err.strip().splitlines()
    finally:
        first.send_signal(signal.SIGTERM)
        first.wait(timeout=300)  # a loaded CI machine; the loop stops within a frame
    assert status == 2
    assert len(err) == 1 and "--out" in err[0] and f"pid {first.pid}" in err[0], err
    assert first.returncode == 143  # stopped like Ctrl-C, not failed
    assert not (tmp_path / ".run.lock").exists()  # released on the way out


def test_a_sigterm_whose_raise_a_callback_dropped_still_stops_the_loop(
    tmp_path, monkeypatch, capsys
):
    # Python drops an exception raised in a ctypes callback (numba's compiler cache
    # calls llvmlite that way): the run then went on for its whole length (CI, 2026-12)
    from soapy_pwfs.loop.reconstruction import Reconstruction
    from soapy_pwfs.runtime import stop_requests

    estimate = Reconstruction.estimate

    def signal_dropped_in_a_callback(self, slopes, commands):
        if not stop_requests.pending():
            stop_requests.note(signal.SIGTERM)  # the handler ran; its raise was lost
        return estimate(self, slopes, commands)

    monkeypatch.setattr(Reconstruction, "estimate", signal_dropped_in_a_callback)
    out = tmp_path / "run"
    status = cli.main(["run", _config(tmp_path, frames=200), "--out", str(out), "--no-figures"])
    assert status == 143
    assert "interrupted after 1 frames" in capsys.readouterr().err
    assert json.loads((out / "summary.json").read_text())["frames"] == 1
    assert not stop_requests.pending()  # the next loop of this process runs


def test_a_second_sweep_into_one_folder_is_refused_naming_the_first(tmp_path, capsys):
    from soapy_pwfs.runtime.cache import exclusive_lock

    out = tmp_path / "sweep"
    out.mkdir()
    with exclusive_lock(out / ".sweep.lock"):
        status = cli.main(["sweep", _config(tmp_path), "--out", str(out), "--seeds", "1"])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and len(err) == 1
    assert "--out" in err[0] and f"pid {os.getpid()}" in err[0]
    assert not (out / "points").exists()  # nothing was run


def test_a_second_ctrl_c_while_writing_keeps_the_frames(tmp_path, monkeypatch, capsys):
    import soapy_pwfs.interfaces.outputs

    write_files = soapy_pwfs.interfaces.outputs._write_files

    def interrupted_write(*args, **kwargs):
        os.kill(os.getpid(), signal.SIGINT)  # the user presses Ctrl-C again
        time.sleep(0.05)
        write_files(*args, **kwargs)

    monkeypatch.setattr(soapy_pwfs.interfaces.outputs, "_write_files", interrupted_write)
    out = tmp_path / "run"
    status = cli.main(["run", _config(tmp_path), "--out", str(out), "--no-figures"])
    err = capsys.readouterr().err
    assert status == 130
    assert "stopped while the run folder was written: it was completed first" in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == 20  # every frame kept
    with np.load(out / "telemetry.npz") as data:
        assert len(data["strehl"]) == 20


@pytest.mark.slow
def test_a_saved_run_is_not_reported_as_failed_when_the_reader_of_stdout_is_gone(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "soapy_pwfs", "run", _config(tmp_path), "--out", str(out)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    proc.stdout.close()  # `soapy_pwfs run ... | head` with head already gone
    err = proc.stderr.read()
    proc.wait(timeout=300)
    assert proc.returncode == 0, err
    assert "error" not in err and "Traceback" not in err, err
    assert (out / "summary.json").is_file()


# ----------------------------------------------------------------------------- cache


def _populated_cache(root: Path) -> dict[str, Path]:
    """A cache as the package leaves it, plus a user's files and an impostor."""
    cache = DiskCache(root)
    inputs = {"n": 3}
    cache.save("kl", hash_inputs(inputs), inputs=inputs, modes=np.ones((3, 4, 4)))
    WisdomFile.default("single").write(b"(fftw-3.3.10 fftwf_wisdom)\n")
    files = {
        "entry": cache.path("kl", hash_inputs(inputs)),
        "wisdom": root / "fftw_wisdom_single.bin",
        "temporary": root / f".kl_{hash_inputs(inputs)}.npz.ab12cd.tmp",
        "notes": root / "notes.txt",
        "impostor": root / "interaction_0123456789abcdef.npz",  # our name, not our record
        "folder": root / "mine",
    }
    files["temporary"].write_bytes(b"torn")
    files["notes"].write_text("mine")
    files["impostor"].write_bytes(b"not an npz of ours")
    files["folder"].mkdir()
    (files["folder"] / "data.txt").write_text("mine too")
    return files


def test_cache_clear_removes_only_what_the_package_wrote(tmp_path, monkeypatch, capsys):
    root = tmp_path / "cache"
    monkeypatch.setenv("SOAPY_PWFS_CACHE", str(root))
    files = _populated_cache(root)
    assert cli.main(["cache", "--clear"]) == 0
    out = capsys.readouterr().out
    assert "removed 3 files" in out and "kept 3 entries" in out
    for name in ("entry", "wisdom", "temporary"):
        assert not files[name].exists(), name
    for name in ("notes", "impostor", "folder"):
        assert files[name].exists(), name
    assert (files["folder"] / "data.txt").read_text() == "mine too"


def test_cache_clear_refuses_a_folder_that_is_not_a_cache(tmp_path, monkeypatch, capsys):
    home = tmp_path / "home"
    (home / "thesis").mkdir(parents=True)
    (home / "thesis" / "thesis.tex").write_text("precious")
    (home / ".bashrc").write_text("precious")
    monkeypatch.setenv("SOAPY_PWFS_CACHE", str(home))
    assert cli.main(["cache", "--clear"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "SOAPY_PWFS_CACHE" in err[0] and str(home) in err[0]
    assert (home / "thesis" / "thesis.tex").read_text() == "precious"
    assert (home / ".bashrc").exists()


def test_stale_cache_temporaries_are_cleaned_young_ones_kept(tmp_path):
    root = tmp_path / "cache"
    root.mkdir()
    stale = root / ".interaction_0123456789abcdef.npz.x1y2.tmp"
    young = root / ".kl_0123456789abcdef.npz.z3w4.tmp"
    for path in (stale, young):
        path.write_bytes(b"a killed writer's bytes")
    hour_ago = time.time() - 3600
    os.utime(stale, (hour_ago, hour_ago))
    DiskCache(root)
    assert not stale.exists()
    assert young.exists()  # may belong to a process writing right now


@pytest.mark.parametrize("umask", [0o022, 0o002])
def test_cache_entries_honour_the_umask(tmp_path, umask):
    old = os.umask(umask)
    try:
        DiskCache(tmp_path).save("kl", "0123456789abcdef", modes=np.ones(3))
    finally:
        os.umask(old)
    assert _mode(tmp_path / "kl_0123456789abcdef.npz") == 0o666 & ~umask
