"""Sweeps: grid expansion, results written per point, resume skips finished points."""

from __future__ import annotations

import csv
import functools

import pytest
import yaml

from soapy_pwfs.experiments.sweep import run_sweep
from soapy_pwfs.experiments.sweep_grid import expand_grid
from tests.helpers import small


def test_grid_expansion_with_variants_and_seeds():
    points = expand_grid(
        {"photometry.magnitude": [5, 10]},
        {"a": {"control.gain": 0.3}, "b": {"control.gain": 0.5}},
        [1, 2],
    )
    assert len(points) == 8
    assert len({p.point_id for p in points}) == 8
    again = expand_grid(
        {"photometry.magnitude": [5, 10]},
        {"a": {"control.gain": 0.3}, "b": {"control.gain": 0.5}},
        [1, 2],
    )
    assert [p.point_id for p in points] == [p.point_id for p in again]


def test_sweep_writes_each_point_and_resumes(tmp_path):
    cfg = tmp_path / "base.yaml"
    cfg.write_text(yaml.safe_dump(small(loop={"frames": 12, "burn_in_frames": 2})))
    out = tmp_path / "sweep"
    rows = run_sweep(cfg, {"photometry.magnitude": [4.0, 16.0]}, seeds=2, out_dir=out)
    assert len(rows) == 4 and len(list((out / "points").glob("*.json"))) == 4
    with open(out / "results_mean.csv") as handle:
        mean = {
            float(r["photometry.magnitude"]): float(r["strehl_mean"])
            for r in csv.DictReader(handle)
        }
    assert mean[4.0] > mean[16.0]  # a bright star corrects better than a mag-16 one
    # Resume: a finished point is not run again (its file is left untouched).
    stamp = {p.name: p.stat().st_mtime_ns for p in (out / "points").glob("*.json")}
    lines = []
    rows = run_sweep(
        cfg, {"photometry.magnitude": [4.0, 16.0]}, seeds=2, out_dir=out, progress=lines.append
    )
    assert "4 already done, 0 to run" in lines[0]
    assert {p.name: p.stat().st_mtime_ns for p in (out / "points").glob("*.json")} == stamp
    assert len(rows) == 4


@pytest.mark.slow
def test_sweep_on_a_local_dask_cluster_matches_serial(tmp_path):
    """The Dask scheduler (optional extra) gives the same rows as the serial one."""
    import pytest

    pytest.importorskip("dask.distributed")
    cfg = tmp_path / "base.yaml"
    cfg.write_text(yaml.safe_dump(small(loop={"frames": 10, "burn_in_frames": 2})))
    serial = run_sweep(cfg, {"photometry.magnitude": [6.0]}, seeds=2, out_dir=tmp_path / "s")
    dask_rows = run_sweep(
        cfg, {"photometry.magnitude": [6.0]}, seeds=2, out_dir=tmp_path / "d", scheduler="dask"
    )
    key = lambda r: r["point_id"]  # noqa: E731
    for a, b in zip(sorted(serial, key=key), sorted(dask_rows, key=key), strict=True):
        assert a["point_id"] == b["point_id"]
        # Another process may plan its FFTs differently (FFTW_MEASURE times candidate
        # algorithms): float32 rounding differs, nothing else.
        assert abs(a["long_exposure_strehl"] - b["long_exposure_strehl"]) < 1e-6


def _base(tmp_path, frames=12, **sections):
    cfg = tmp_path / "base.yaml"
    cfg.write_text(yaml.safe_dump(small(loop={"frames": frames, "burn_in_frames": 2}, **sections)))
    return cfg


def test_resume_reuses_only_points_whose_fingerprint_matches(tmp_path):
    """Other --frames, an edited base file or a --set: the stored points are recomputed,
    and the report says which setting changed; the same settings reuse them."""
    import json

    cfg, out = _base(tmp_path), tmp_path / "sweep"
    grid = {"photometry.magnitude": [6.0]}
    run_sweep(cfg, grid, seeds=1, out_dir=out, frames=8)
    lines: list[str] = []
    rows = run_sweep(cfg, grid, seeds=1, out_dir=out, frames=10, progress=lines.append)
    assert "0 already done, 1 to run (1 to recompute, 0 new)" in lines[0]
    assert "loop.frames 8 -> 10" in lines[1]
    assert rows[0]["frames"] == 10
    stored = json.loads(next((out / "points").glob("*.json")).read_text())
    assert stored["frames"] == 10 and stored["config"]["loop"]["frames"] == 10

    cfg.write_text(cfg.read_text().replace("scheme: single", "scheme: single\n  gain: 0.3"))
    lines.clear()
    run_sweep(cfg, grid, seeds=1, out_dir=out, frames=10, progress=lines.append)
    assert "control.gain 0.6 -> 0.3" in lines[1]

    lines.clear()
    rows = run_sweep(
        cfg,
        grid,
        seeds=1,
        out_dir=out,
        frames=10,
        overrides={"control.gain": 0.2},
        progress=lines.append,
    )
    assert "control.gain 0.3 -> 0.2" in lines[1]
    assert (
        json.loads(next((out / "points").glob("*.json")).read_text())["config"]["control"]["gain"]
        == 0.2
    )

    lines.clear()
    run_sweep(
        cfg,
        grid,
        seeds=1,
        out_dir=out,
        frames=10,
        overrides={"control.gain": 0.2},
        progress=lines.append,
    )
    assert "1 already done, 0 to run" in lines[0]


def test_a_point_from_an_older_version_is_recomputed(tmp_path):
    import json

    cfg, out = _base(tmp_path), tmp_path / "sweep"
    run_sweep(cfg, {}, seeds=1, out_dir=out)
    (path,) = (out / "points").glob("*.json")
    row = json.loads(path.read_text())
    del row["fingerprint"], row["integrity"]  # an older version wrote neither
    path.write_text(json.dumps(row))
    lines: list[str] = []
    run_sweep(cfg, {}, seeds=1, out_dir=out, progress=lines.append)
    assert "no integrity record" in lines[0]  # flagged, readable
    assert "no fingerprint" in lines[2]


def test_an_interrupted_point_is_never_recorded(tmp_path, monkeypatch, capsys):
    """Ctrl-C in the middle of a point: exit 130, no point file, and a resume runs it."""
    from soapy_pwfs import cli
    from soapy_pwfs.control import integrator

    cfg, out = _base(tmp_path, frames=30), tmp_path / "sweep"
    real = integrator.Integrator.step
    calls = {"n": 0}

    def interrupt_at_frame_10(self, estimate):
        calls["n"] += 1
        if calls["n"] == 10:
            raise KeyboardInterrupt
        return real(self, estimate)

    monkeypatch.setattr(integrator.Integrator, "step", interrupt_at_frame_10)
    status = cli.main(["sweep", str(cfg), "--out", str(out), "--seeds", "1", "--no-figures"])
    assert status == 130 and calls["n"] == 10
    assert list((out / "points").iterdir()) == []
    assert not (out / "results.csv").exists()
    monkeypatch.setattr(integrator.Integrator, "step", real)
    lines: list[str] = []
    rows = run_sweep(cfg, {}, seeds=1, out_dir=out, progress=lines.append)
    assert "0 already done, 1 to run" in lines[0] and rows[0]["frames"] == 30


def _children(pid: int) -> set[int]:
    import os

    out = set()
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as handle:
                    fields = handle.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid and fields[0] != "Z":
                out.add(int(entry))
    return out


def _start_sweep(tmp_path, *extra):
    import subprocess
    import sys
    import threading
    import time

    cfg = _base(tmp_path, frames=200000)
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "soapy_pwfs",
            "sweep",
            str(cfg),
            "--out",
            str(tmp_path / "s"),
            "--seeds",
            "1",
            "--no-figures",
            *extra,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    lines: list[str] = []
    threading.Thread(target=lambda: lines.extend(proc.stderr), daemon=True).start()
    deadline = time.time() + 60
    while time.time() < deadline and not any(line.startswith("sweep:") for line in lines):
        time.sleep(0.1)
    return proc, lines


@pytest.mark.slow
def test_sigterm_stops_a_sweep_without_recording_the_cut_point(tmp_path):
    import signal
    import time

    proc, lines = _start_sweep(tmp_path)
    time.sleep(3.0)  # inside the point's loop
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=60) == 143, "".join(lines)
    assert list((tmp_path / "s" / "points").iterdir()) == []


@pytest.mark.slow
def test_killing_the_sweep_ends_its_process_workers(tmp_path):
    """SIGKILL of the parent (nothing runs in it to clean up): its pool workers exit
    instead of finishing their points as orphans."""
    import os
    import signal
    import time

    proc, lines = _start_sweep(tmp_path, "--scheduler", "processes")
    deadline = time.time() + 30
    workers: set[int] = set()
    while time.time() < deadline and not workers:
        workers = _children(proc.pid)
        time.sleep(0.1)
    assert workers, "".join(lines)
    time.sleep(1.0)  # the worker is computing its point
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)
    deadline = time.time() + 15
    alive = workers
    while time.time() < deadline and alive:
        alive = {pid for pid in alive if os.path.exists(f"/proc/{pid}") and _state(pid) != "Z"}
        time.sleep(0.2)
    assert not alive, f"orphaned workers {alive}"
    assert list((tmp_path / "s" / "points").iterdir()) == []


def _state(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/stat") as handle:
            return handle.read().rsplit(")", 1)[1].split()[0]
    except OSError:
        return "Z"


def test_sweep_set_applies_to_every_point(tmp_path, capsys):
    import json

    from soapy_pwfs import cli

    cfg, out = _base(tmp_path, frames=8), tmp_path / "sweep"
    argv = ["sweep", str(cfg), "--out", str(out), "--seeds", "2", "--no-figures"]
    assert (
        cli.main([*argv, "--set", "control.gain=0.2", "--set", "photometry.throughput=5e-1"]) == 0
    )
    stored = [json.loads(p.read_text()) for p in (out / "points").glob("*.json")]
    assert len(stored) == 2
    assert all(r["config"]["control"]["gain"] == 0.2 for r in stored)
    assert all(r["config"]["photometry"]["throughput"] == 0.5 for r in stored)
    assert yaml.safe_load((out / "sweep.yaml").read_text())["set"]["control.gain"] == 0.2
    capsys.readouterr()
    assert cli.main(argv) == 0  # without --set: other settings, so both are recomputed
    assert "0 already done, 2 to run (2 to recompute" in capsys.readouterr().err


@pytest.mark.slow
def test_sigterm_ends_a_process_sweep_and_its_workers(tmp_path):
    import os
    import signal
    import time

    proc, lines = _start_sweep(tmp_path, "--scheduler", "processes")
    deadline = time.time() + 30
    workers: set[int] = set()
    while time.time() < deadline and not workers:
        workers = _children(proc.pid)
        time.sleep(0.1)
    assert workers, "".join(lines)
    time.sleep(1.0)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=30) == 143, "".join(lines)
    alive = {pid for pid in workers if os.path.exists(f"/proc/{pid}") and _state(pid) != "Z"}
    assert not alive
    assert list((tmp_path / "s" / "points").iterdir()) == []


def test_sweeps_sharing_a_store_run_each_configuration_once(tmp_path):
    """Two sweeps that name the same runs differently (another variant name, a key set
    to its default) take each other's finished runs from the store; another setting is
    a new run."""
    cfg, store = _base(tmp_path), tmp_path / "store"
    grid = {"photometry.magnitude": [6.0, 14.0]}
    first = run_sweep(cfg, grid, seeds=1, out_dir=tmp_path / "a", variants={"x": {}}, store=store)
    assert len(list(store.glob("*.json"))) == 2
    lines: list[str] = []
    shared = functools.partial(run_sweep, cfg, grid, seeds=1, store=store, progress=lines.append)
    same = {"y": {"control.gain": 0.6}}  # the base file's gain: the same configuration
    second = shared(out_dir=tmp_path / "b", variants=same)
    assert "2 already done, 2 of them from the store" in lines[0] and "0 to run" in lines[0]
    by_mag = lambda rows: {r["photometry.magnitude"]: r for r in rows}  # noqa: E731
    for mag, row in by_mag(second).items():
        assert row["variant"] == "y"  # this sweep's labels, the stored results
        assert row["long_exposure_strehl"] == by_mag(first)[mag]["long_exposure_strehl"]
    # no variants at all: none of the first sweep's labels comes along
    lines.clear()
    plain = shared(out_dir=tmp_path / "p")
    assert "0 to run" in lines[0] and all("variant" not in r for r in plain)
    assert "variant" not in (tmp_path / "p" / "results.csv").read_text().splitlines()[0]
    # the relabelled rows are this sweep's own points now: a resume needs no store
    lines.clear()
    run_sweep(cfg, grid, seeds=1, out_dir=tmp_path / "b", variants=same, progress=lines.append)
    assert "2 already done, 0 to run" in lines[0]
    lines.clear()
    shared(out_dir=tmp_path / "c", variants={"z": {"control.gain": 0.3}})
    assert "0 already done, 2 to run" in lines[0]
    assert len(list(store.glob("*.json"))) == 4


def test_the_half_run_exposures_add_up_to_the_whole_run(tmp_path):
    """The two halves' long exposures are the whole run's, split: their frame-weighted
    Strehl is the whole run's (the PSF peak sits at the centre in both halves)."""
    cfg = _base(tmp_path, frames=40)
    (row,) = run_sweep(cfg, {}, seeds=1, out_dir=tmp_path / "s")
    first, second = row["long_exposure_strehl_halves"]
    after_burn_in = 40 - 2
    n1 = after_burn_in // 2
    whole = (n1 * first + (after_burn_in - n1) * second) / after_burn_in
    assert abs(whole - row["long_exposure_strehl"]) < 1e-9
    assert first != second  # two different stretches of turbulence


def test_a_sweep_point_skips_the_modal_telemetry_and_gets_the_same_loop(tmp_path):
    """Telemetry never feeds the loop: without it (as a sweep point runs) every Strehl and
    residual is the same to the bit."""
    import numpy as np

    from soapy_pwfs.assembly import config_from_dict
    from soapy_pwfs.loop import Simulation

    config = config_from_dict(
        small(loop={"frames": 25, "burn_in_frames": 5}, output={"save_modal_telemetry": True})
    )
    full = Simulation(config).run()
    lean = Simulation(config).run(modal_telemetry=False)  # the same atmosphere, anew
    assert full.true_modes_nm is not None and lean.true_modes_nm is None
    assert np.array_equal(full.strehl, lean.strehl)
    assert np.array_equal(full.residual_rms_nm, lean.residual_rms_nm)
    assert full.long_exposure_strehl == lean.long_exposure_strehl


def test_a_run_another_sweep_stores_meanwhile_is_taken_not_run_again(tmp_path):
    """Two sweeps sharing a store at the same time: a point the other one finished after
    this one started is read from the store when this one reaches it."""
    import shutil

    cfg, store, other = _base(tmp_path), tmp_path / "store", tmp_path / "other_store"
    grid = {"photometry.magnitude": [6.0, 14.0]}
    run_sweep(cfg, grid, seeds=1, out_dir=tmp_path / "a", store=other)
    lines: list[str] = []

    def progress(line: str) -> None:
        lines.append(line)
        if line.startswith("sweep: 2 points"):  # reported before the first point runs
            shutil.copytree(other, store, dirs_exist_ok=True)

    store.mkdir()
    calls = []
    import soapy_pwfs.experiments.sweep_schedulers as schedulers

    original = schedulers.run_point
    schedulers.run_point = lambda *a, **k: calls.append(a) or original(*a, **k)
    try:
        rows = run_sweep(cfg, grid, seeds=1, out_dir=tmp_path / "b", store=store, progress=progress)
    finally:
        schedulers.run_point = original
    assert "0 already done, 2 to run" in lines[0]
    assert calls == [] and len(rows) == 2


def test_a_store_that_is_a_file_is_refused_before_anything_runs(tmp_path):
    import pytest

    from soapy_pwfs.errors import ConfigError

    cfg, store = _base(tmp_path), tmp_path / "store"
    store.write_text("not a folder")
    with pytest.raises(ConfigError) as err:
        run_sweep(cfg, {}, seeds=1, out_dir=tmp_path / "s", store=store)
    assert "--store" in str(err.value) and not (tmp_path / "s" / "points").exists()


def test_a_sweep_point_runs_its_loop_without_modal_telemetry(tmp_path, monkeypatch):
    from soapy_pwfs.loop import Simulation

    seen = []
    original = Simulation.run

    def spy(self, *args, **kwargs):
        seen.append(kwargs.get("modal_telemetry"))
        return original(self, *args, **kwargs)

    monkeypatch.setattr(Simulation, "run", spy)
    run_sweep(_base(tmp_path), {}, seeds=1, out_dir=tmp_path / "s")
    assert seen == [False]


def _stored_by_magnitude(store) -> dict[float, object]:
    import json

    return {
        json.loads(p.read_text())["config"]["photometry"]["magnitude"]: p
        for p in store.glob("*.json")
    }


def _claim_file(store, stored_path, pid: int):
    import json
    import socket
    import time

    from soapy_pwfs.experiments.store_claims import claim_path

    path = claim_path(store, stored_path.stem)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"host": socket.gethostname(), "pid": pid, "started": time.time()}))
    return path


def _counting_run_point(monkeypatch):
    import soapy_pwfs.experiments.sweep_schedulers as schedulers

    calls = []
    original = schedulers.run_point

    def counted(base, point, *args, **kwargs):
        calls.append(dict(point.labels))
        return original(base, point, *args, **kwargs)

    monkeypatch.setattr(schedulers, "run_point", counted)
    monkeypatch.setattr(schedulers, "CLAIM_POLL_S", 0.05)
    return calls


def test_a_run_another_process_is_computing_is_deferred_then_taken_from_the_store(
    tmp_path, monkeypatch
):
    """Its claim makes this sweep run its other points first and then wait for the
    owner to store it, instead of computing it a second time."""
    import shutil
    import subprocess

    cfg, store, other = _base(tmp_path), tmp_path / "store", tmp_path / "other_store"
    grid = {"photometry.magnitude": [6.0, 14.0]}
    run_sweep(cfg, grid, seeds=1, out_dir=tmp_path / "a", store=other)
    finished_elsewhere = _stored_by_magnitude(other)[6.0]
    owner = subprocess.Popen(["sleep", "60"])
    try:
        claim = _claim_file(store, finished_elsewhere, owner.pid)
        lines: list[str] = []

        def progress(line: str) -> None:
            lines.append(line)
            if line.startswith("sweep: waiting for 1 run"):  # the owner finishes it
                shutil.copy(finished_elsewhere, store / finished_elsewhere.name)
                claim.unlink()

        calls = _counting_run_point(monkeypatch)
        rows = run_sweep(cfg, grid, seeds=1, out_dir=tmp_path / "b", store=store, progress=progress)
    finally:
        owner.kill()
        owner.wait()
    assert [c["photometry.magnitude"] for c in calls] == [14.0]  # the claimed one not run
    assert sorted(r["photometry.magnitude"] for r in rows) == [6.0, 14.0]
    assert any(line.startswith("sweep: waiting for 1 run") for line in lines)
    assert list((store / "claims").iterdir()) == []


def test_a_claim_whose_process_is_gone_is_taken_over(tmp_path, monkeypatch):
    import subprocess

    cfg, store, other = _base(tmp_path), tmp_path / "store", tmp_path / "other_store"
    grid = {"photometry.magnitude": [6.0, 14.0]}
    run_sweep(cfg, grid, seeds=1, out_dir=tmp_path / "a", store=other)
    dead = subprocess.Popen(["true"])
    dead.wait()
    _claim_file(store, _stored_by_magnitude(other)[6.0], dead.pid)
    calls = _counting_run_point(monkeypatch)
    rows = run_sweep(cfg, grid, seeds=1, out_dir=tmp_path / "b", store=store)
    assert sorted(c["photometry.magnitude"] for c in calls) == [6.0, 14.0]
    assert len(rows) == 2 and list((store / "claims").iterdir()) == []
    assert sorted(_stored_by_magnitude(store)) == [6.0, 14.0]


def test_claims_torn_or_from_another_host_expire(tmp_path):
    import json
    import os
    import time

    from soapy_pwfs.experiments.store_claims import (
        CLAIM_MAX_AGE_S,
        TORN_CLAIM_GRACE_S,
        claim_is_live,
        release,
        try_claim,
    )

    torn = tmp_path / "torn.claim"
    torn.write_text("")  # created, not yet written
    assert claim_is_live(torn)
    old = time.time() - 2 * TORN_CLAIM_GRACE_S
    os.utime(torn, (old, old))
    assert not claim_is_live(torn)
    far = tmp_path / "far.claim"
    far.write_text(json.dumps({"host": "elsewhere.invalid", "pid": 1, "started": time.time()}))
    assert claim_is_live(far)
    assert not claim_is_live(far, now=time.time() + 2 * CLAIM_MAX_AGE_S)
    mine = try_claim(tmp_path, "0123456789abcdef")
    assert mine is not None and json.loads(mine.read_text())["pid"] == os.getpid()
    release(mine)
    assert not mine.exists()


def test_the_sweep_definition_writes_shared_values_in_full(tmp_path):
    """Two variants sharing one list object: sweep.yaml spells it twice, no YAML anchor."""
    import yaml

    from soapy_pwfs.experiments import sweep

    shared = [585, 855]
    variants = {"a": {"wfs.wavelengths_nm": shared}, "b": {"wfs.wavelengths_nm": shared}}
    sweep._write_definition(tmp_path, "base.yaml", {}, {}, variants, [1, 2], 100)
    text = (tmp_path / "sweep.yaml").read_text()
    assert "&id" not in text and "*id" not in text
    assert yaml.safe_load(text)["variants"]["b"]["wfs.wavelengths_nm"] == shared


@pytest.mark.slow
def test_sweep_precision_stops_each_point_at_its_target(tmp_path):
    """``sweep --precision``: each point stops at its own error (recorded with its batch
    Strehls), at most --frames frames."""
    import json

    from soapy_pwfs import cli

    cfg, out = _base(tmp_path, frames=400, numerics={"fft_planner": "estimate"}), tmp_path / "s"
    args = ["sweep", str(cfg), "--out", str(out), "--seeds", "1", "--no-figures"]
    status = cli.main([*args, "--precision", "0.05", "--set", "loop.precision_batch_frames=10"])
    assert status == 0
    (point,) = [json.loads(p.read_text()) for p in (out / "points").glob("*.json")]
    assert point["precision"]["reached"] and point["precision"]["standard_error"] <= 0.05
    assert point["frames"] < 400 and len(point["precision"]["batch_strehls"]) >= 10
