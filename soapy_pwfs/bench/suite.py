"""The benchmark suite: every case in its own process, one JSON result."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

from soapy_pwfs.bench.cases import GAIN_UPDATE_CASES, shipped_path
from soapy_pwfs.bench.summary import machine_info, summarise
from soapy_pwfs.bench.timing import Report
from soapy_pwfs.runtime.cache import atomic_write_text

#: (detector pupil px, oversampling) of the sampling sweep: 80, 200 and 500 phase px.
SAMPLINGS = ((40, 2), (100, 2), (250, 2))
BAND_SETS = {1: (1700.0,), 2: (500.0, 1700.0), 5: (500.0, 800.0, 1100.0, 1400.0, 1700.0)}


def _subprocess_case(kind: str, payload: dict, report: Report) -> dict:
    code = (
        "import json,sys; from soapy_pwfs import bench; "
        f"print(json.dumps(bench.{kind}(**json.loads(sys.argv[1]))))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code, json.dumps(payload)],
        capture_output=True,
        text=True,
        timeout=3600,
    )
    if out.returncode != 0:
        report(f"  case failed: {out.stderr.strip().splitlines()[-1:]}")
        return {"case": kind, "error": out.stderr[-2000:], **payload}
    return json.loads(out.stdout.strip().splitlines()[-1])


def _peer_cases(report: Report, oopao_phase_px: str = "80") -> list[dict]:
    root = Path(__file__).resolve().parents[2]
    python = root / ".peers" / "bin" / "python"
    scripts = root.parent / "shared" / "peers"
    results = []
    if not python.exists() or not scripts.exists():
        report("  peers: no .peers venv or ../shared/peers; skipped (see shared/peers/README.md)")
        return results
    for name in ("time_oopao.py", "time_specula.py", "time_hcipy.py"):
        report(f"  peer {name}")
        # OOPAO also at the campaign's 160 phase px (issue 9); the others at 80.
        res = oopao_phase_px if name == "time_oopao.py" else "80"
        env = {**os.environ, "RES": res, "NREP": "15"}
        out = subprocess.run(
            [str(python), str(scripts / name)],
            capture_output=True,
            text=True,
            env=env,
            timeout=1800,
        )
        for line in out.stdout.splitlines():
            line = line.strip()
            if line.startswith("{"):
                results.append({"case": "peer", **json.loads(line)})
    return results


def run_benchmarks(
    config: str | None = None,
    quick: bool = False,
    out: str | Path = "benchmarks/results/bench.json",
    peers: bool = False,
    report: Report | None = None,
) -> dict:
    """Run the benchmark suite and write its JSON result."""
    report = report or (lambda line: None)
    repeats = 7 if quick else 15
    cases: list[dict] = []
    samplings = SAMPLINGS[:1] if quick else SAMPLINGS
    for n_det, k in samplings:
        for n_bands in (1, 2) if quick else (1, 2, 5):
            if n_det == 250 and n_bands == 5:
                continue  # minutes per frame and nothing new: cost is linear in points
            report(f"wfs: {n_det} px pupils, {n_bands} band(s)")
            reps = repeats if n_det <= 40 else max(3, repeats // 5)
            cases.append(
                _subprocess_case(
                    "wfs_case",
                    {
                        "detector_pupil_px": n_det,
                        "oversampling": k,
                        "wavelengths_nm": list(BAND_SETS[n_bands]),
                        "repeats": reps,
                    },
                    report,
                )
            )
    report("wfs: paper geometry, 16 + 40 points (the peers' counts)")
    cases.append(
        _subprocess_case(
            "wfs_case",
            {
                "detector_pupil_px": 40,
                "oversampling": 2,
                "wavelengths_nm": [500.0, 1700.0],
                "repeats": repeats,
                "points": [40, 16],
            },
            report,
        )
    )
    for path in [config] if config else [shipped_path("pwfs_1700"), shipped_path("mkid_500_1700")]:
        if quick and config is None and "mkid" not in path:
            continue
        report(f"closed loop: {path}")
        cases.append(
            _subprocess_case(
                "loop_case", {"config_path": path, "frames": 100 if quick else 300}, report
            )
        )
    if not quick and config is None:
        # The paper campaign's cases at 160 phase px (r0(500 nm) = 2.4 px): the optics
        # of one and two bands, and the single-500 loop with two-band optics (the
        # scheme only picks band 0) against one-band optics.
        for bands in ([500.0], [500.0, 1700.0]):
            report(f"wfs: 160 phase px, bands {bands}")
            cases.append(
                _subprocess_case(
                    "wfs_case",
                    {
                        "detector_pupil_px": 40,
                        "oversampling": 4,
                        "wavelengths_nm": bands,
                        "repeats": max(3, repeats // 3),
                    },
                    report,
                )
            )
        paper = shipped_path("mkid_500_1700")
        for label, overrides in (
            ("single500_of_2bands_160px", {"control.scheme": "single", "control.band": 0}),
            (
                "single500_1band_160px",
                {
                    "control.scheme": "single",
                    "control.band": 0,
                    "wfs.wavelengths_nm": [500.0],
                    "wfs.bandwidths_nm": [50.0],
                },
            ),
        ):
            report(f"closed loop: {label}")
            cases.append(
                _subprocess_case(
                    "loop_case",
                    {"config_path": paper, "frames": 300, "overrides": overrides, "label": label},
                    report,
                )
            )
    for n_modes, window in GAIN_UPDATE_CASES[:1] if quick else GAIN_UPDATE_CASES:
        report(f"modal gain update: {n_modes} modes, {window}-frame window")
        cases.append(
            _subprocess_case(
                "optimizer_update_cost", {"n_modes": n_modes, "window_frames": window}, report
            )
        )
    if not quick:
        report("modal gain probe: the paper's two-band sensor (160 phase px)")
        two_band = shipped_path("mkid_500_1700")
        cases.append(_subprocess_case("gain_probe_cost", {"config_path": two_band}, report))
    if peers:
        cases += _peer_cases(report, "80" if quick else "80 160")
    result = {
        "machine": machine_info(),
        "quick": quick,
        "cases": cases,
        "summary": summarise(cases),
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
    }
    _write_result(Path(out), result, report)
    return result


#: Single cases of ``soapy_pwfs bench --case NAME``: the bench function and its payload.
NAMED_CASES = {"elt": ("elt_case", {"frames": 40})}


def run_named_case(name: str, out: str | Path, report: Report | None = None) -> dict:
    """One named case (``NAMED_CASES``) in its own process, written as a bench JSON."""
    report = report or (lambda line: None)
    kind, payload = NAMED_CASES[name]
    report(f"case {name}: {kind}({payload})")
    case = _subprocess_case(kind, payload, report)
    summary = {
        key: case.get(key)
        for key in (
            "build_s",
            "setup_s",
            "seconds_per_frame",
            "loop_frame_ms",
            "loop_wfs_frame_ms",
            "loop_over_wfs",
            "long_exposure_strehl",
            "n_modes",
            "dm_basis",
            "dm_mib",
            "peak_rss_mib",
            "error",
        )
        if key in case
    }
    result = {
        "machine": machine_info(),
        "case": name,
        "cases": [case],
        "summary": summary,
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
    }
    _write_result(Path(out), result, report)
    return result


def _write_result(out: Path, result: dict, report: Callable[[str], None]) -> None:
    """Write a benchmark result as JSON (atomically: an interrupted write leaves none)."""
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, json.dumps(result, indent=1, default=str) + "\n")
    report(f"wrote {out}")


def run_stream_benchmark(
    out: str | Path = "benchmarks/results/bench_stream.json",
    report: Report | None = None,
    magnitudes=(6.0, 7.0, 8.0),
) -> dict:
    """The photon-stream case alone (``soapy_pwfs bench --stream``); writes its JSON."""
    report = report or (lambda line: None)
    cases = []
    for mag in magnitudes:
        report(f"stream: magnitude {mag:g}, stream vs frame mode")
        cases.append(_subprocess_case("stream_case", {"magnitude": mag}, report))
    result = {
        "machine": machine_info(),
        "cases": cases,
        "summary": {
            f"stream_mag{c['magnitude']:g}": {
                k: (round(v, 3) if isinstance(v, float) else v)
                for k, v in c.items()
                if k not in ("case", "magnitude")
            }
            for c in cases
            if "error" not in c
        },
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
    }
    _write_result(Path(out), result, report)
    return result
