"""Photon-stream experiments (issue 12): fixed exposure against fixed photon count.

``python -m soapy_pwfs.experiments.photon_stream --out docs/figures`` runs, on the
paper's single-band sensor (conf/pwfs_1700.yaml: 8 m, 80 phase px, 1700 nm, 12
modulation points, 500 KL modes, 1 kHz cycle, no dead time) with 4 sub-steps per
modulation cycle and turbulence advanced every sub-step:

1. ``budget``: Strehl against magnitude for fixed-exposure frames (one per cycle) and
   fixed-count frames holding the *same mean number of detected photons* (N = the
   fixed-exposure run's mean, M = N), same atmosphere (seed) for both;
2. ``faint``: a fixed count of ``--faint-count`` photons per frame at faint
   magnitudes, so the loop rate follows the photon rate, against 1 kHz fixed exposure.
   The count must exceed the photons of one modulation cycle at every magnitude
   (3000 > 2733 at magnitude 13): a shorter frame sees only part of the modulation
   circle and its slopes do not match the calibration (``soapy_pwfs info`` warns).

3. ``latency``: the budget runs' fixed-count points again with a 3x finer DM clock,
   and fixed exposure with one sub-step of DM latency (does latency explain the gap?).

4. ``imbalance``: no loop; the slope error of a frame that spans a non-integer
   number of cycles (part of the modulation circle counted twice), against photon noise.

Each point is one closed-loop run; the CSV holds Strehl, residual, frame rate, frame
duration and latency per point; one PNG per experiment.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np

from soapy_pwfs.assembly import load_config, load_plan
from soapy_pwfs.loop import Simulation

ROOT = Path(__file__).resolve().parents[2]
BASE_CONFIG = ROOT / "conf" / "pwfs_1700.yaml"
N_SUBSTEPS = 4


def run_point(
    magnitude: float,
    frame_builder: dict,
    cycles: int,
    burn_in: int,
    seed: int = 1,
    gain: float | None = None,
) -> dict:
    """One closed-loop run of the base configuration; returns a result row."""
    overrides = {
        "photometry.magnitude": magnitude,
        "loop.frames": cycles,
        "loop.burn_in_frames": burn_in,
        "seed": seed,
        "output.save_modal_telemetry": False,
        "frame_builder": {"n_substeps": N_SUBSTEPS, **frame_builder},
    }
    if gain is not None:
        overrides["control.gain"] = gain
    config = load_config(BASE_CONFIG, overrides)
    result = Simulation(config).run()
    stream = result.summary(burn_in)["stream"]
    rms = result.residual_rms_nm[burn_in:]
    return {
        "magnitude": magnitude,
        "builder": frame_builder["type"],
        "photons_per_frame_requested": frame_builder.get("fixed_count", {}).get(
            "photons_per_frame", ""
        ),
        "long_exposure_strehl": result.long_exposure_strehl,
        "residual_rms_nm": float(np.mean(rms)),
        "frame_rate_hz": stream["mean_frame_rate_hz"],
        "mean_frame_duration_ms": 1e3 * stream["mean_frame_duration_s"],
        "mean_photons_per_frame": stream["mean_photons_per_frame"],
        "mean_dm_latency_ms": 1e3 * stream["mean_dm_latency_s"],
        "frames_built": stream["frames_built"],
        "frames_superseded": stream["frames_superseded"],
        "cycles": cycles,
        "burn_in_cycles": burn_in,
        "seed": seed,
        "seconds_per_cycle": result.seconds_per_frame,
    }


def budget_experiment(magnitudes, cycles: int, burn_in: int, report) -> list[dict]:
    """Fixed exposure vs fixed count at the same mean detected photons per frame."""
    rows = []
    for mag in magnitudes:
        exposure = run_point(mag, {"type": "fixed_exposure", "stream": True}, cycles, burn_in)
        n = max(1, round(exposure["mean_photons_per_frame"]))
        count = run_point(
            mag,
            {
                "type": "fixed_count",
                "fixed_count": {"photons_per_frame": n, "update_every_photons": n},
            },
            cycles,
            burn_in,
        )
        for row in (exposure, count):
            row["experiment"] = "budget"
            rows.append(row)
        report(
            f"budget mag {mag:g}: N={n}, Strehl exposure {exposure['long_exposure_strehl']:.3f}"
            f" count {count['long_exposure_strehl']:.3f}"
        )
    return rows


def faint_experiment(magnitudes, count: int, cycles: int, burn_in: int, report) -> list[dict]:
    """Fixed count (loop rate follows the photons) vs 1 kHz fixed exposure, faint stars."""
    rows = []
    for mag in magnitudes:
        exposure = run_point(mag, {"type": "fixed_exposure", "stream": True}, cycles, burn_in)
        fixed = run_point(
            mag,
            {
                "type": "fixed_count",
                "fixed_count": {"photons_per_frame": count, "update_every_photons": count},
            },
            cycles,
            burn_in,
        )
        whole = run_point(
            mag,
            {
                "type": "fixed_count",
                "fixed_count": {
                    "photons_per_frame": count,
                    "update_every_photons": count,
                    "whole_cycles": True,
                },
            },
            cycles,
            burn_in,
        )
        whole["builder"] = "fixed_count_whole_cycles"
        for row in (exposure, fixed, whole):
            row["experiment"] = "faint"
            rows.append(row)
        report(
            f"faint mag {mag:g}: exposure {exposure['long_exposure_strehl']:.3f}, "
            f"count {fixed['long_exposure_strehl']:.3f} at {fixed['frame_rate_hz']:.0f} Hz, "
            f"whole cycles {whole['long_exposure_strehl']:.3f} at "
            f"{whole['frame_rate_hz']:.0f} Hz"
        )
    return rows


def latency_check(budget_rows: list[dict], cycles: int, burn_in: int, report) -> list[dict]:
    """Does the DM latency explain the fixed-count deficit? Two variants per magnitude.

    Fixed-count frames end inside a sub-step, so their command waits for the next
    sub-step boundary (mean half a sub-step, 0.125 ms); fixed-exposure frames end on
    a boundary. Variant 1 gives fixed exposure a whole sub-step of latency (0.25 ms),
    variant 2 gives fixed count a 3x finer DM clock (12 sub-steps).
    """
    rows = []
    for ref in budget_rows:
        if ref["builder"] != "fixed_count":
            continue
        mag, n = ref["magnitude"], int(ref["photons_per_frame_requested"])
        fc = {"photons_per_frame": n, "update_every_photons": n}
        variants = (
            ("fixed_exposure, latency 250 us", {"type": "fixed_exposure", "stream": True}, 250.0),
            ("fixed_count, 12 sub-steps", {"type": "fixed_count", "fixed_count": fc}, None),
        )
        for label, fb, latency in variants:
            fb = dict(fb)
            if latency is not None:
                fb["latency_us"] = latency
            else:
                fb["n_substeps"] = 12
            row = run_point(mag, fb, cycles, burn_in)
            row["experiment"] = "latency_check"
            row["variant"] = label
            rows.append(row)
            report(f"latency check mag {mag:g}, {label}: {row['long_exposure_strehl']:.3f}")
    return rows


def modulation_imbalance(magnitude: float, cycle_counts, report) -> list[dict]:
    """Slope error of a frame spanning a non-integer number of modulation cycles.

    A frame of ``c`` cycles counts part of the circle once more than the rest. On a flat
    wavefront its reference-subtracted slopes are then not zero; through the control
    matrix this is a modal error (nm RMS, averaged over 16 start phases), compared with
    the photon-noise error of a frame of the same photons (noiseless optics, expected
    counts, ``n_substeps`` = 4).
    """
    from soapy_pwfs.assembly.build import build
    from soapy_pwfs.optics.submodulation import SubModulatedPyramid

    c = build(load_plan(BASE_CONFIG, {"photometry.magnitude": magnitude}))
    sub = SubModulatedPyramid(c.optics, N_SUBSTEPS)
    n = c.optics.geometry.n_phase
    flux = c.photons_per_band[:, None, None]
    images = np.stack(
        [c.detector.expected_counts(sub.intensity(np.zeros((n, n)), s) * flux) for s in range(4)]
    )
    per_cycle = float(c.photons_per_band.sum())
    noise_nm2 = float(np.sum((c.control.matrix**2) @ c.sensor.slope_noise_variance()))
    rows = []
    for cycles in cycle_counts:
        errors = []
        span = cycles * N_SUBSTEPS
        for start in np.linspace(0.0, N_SUBSTEPS, 16, endpoint=False):
            weights = np.zeros(N_SUBSTEPS)
            for edge in range(int(start), int(np.ceil(start + span))):
                weights[edge % N_SUBSTEPS] += min(edge + 1, start + span) - max(edge, start)
            frame = np.tensordot(weights, images, axes=1)
            errors.append(np.linalg.norm(c.control.matrix @ c.sensor.slopes_from_frames(frame)))
        photons = cycles * per_cycle
        rows.append(
            {
                "magnitude": magnitude,
                "frame_cycles": cycles,
                "frame_photons": photons,
                "imbalance_error_nm_rms": float(np.sqrt(np.mean(np.square(errors)))),
                "photon_noise_nm_rms": float(np.sqrt(noise_nm2 * per_cycle / photons)),
            }
        )
        report(
            f"imbalance {cycles:g} cycles: {rows[-1]['imbalance_error_nm_rms']:.1f} nm vs "
            f"photon noise {rows[-1]['photon_noise_nm_rms']:.1f} nm"
        )
    return rows


def write_csv(rows: list[dict], path: Path) -> None:
    """All rows, one column per key."""
    keys = list(rows[0])
    with open(path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=keys)
        writer.writeheader()
        writer.writerows(rows)


def plot_budget(rows: list[dict], path: Path) -> None:
    """Strehl vs magnitude, both builders, same photon budget."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.8))
    for builder, style in (("fixed_exposure", "o-"), ("fixed_count", "s--")):
        sel = [r for r in rows if r["builder"] == builder]
        ax.plot(
            [r["magnitude"] for r in sel],
            [r["long_exposure_strehl"] for r in sel],
            style,
            label=builder.replace("_", " "),
        )
    ax.set_xlabel("guide star magnitude (1700 nm band)")
    ax.set_ylabel("long-exposure Strehl at 1650 nm")
    ax.set_ylim(0, 1)
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title("Same mean photons per frame: fixed exposure vs fixed count", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_faint(rows: list[dict], count: int, path: Path) -> None:
    """Strehl and loop rate vs magnitude for a fixed photon count per frame."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(6, 5.2), sharex=True)
    labels = {
        "fixed_exposure": "fixed exposure 1 kHz",
        "fixed_count": f"fixed count N={count}",
        "fixed_count_whole_cycles": f"N>={count} in whole cycles",
    }
    for builder, style in (
        ("fixed_exposure", "o-"),
        ("fixed_count", "s--"),
        ("fixed_count_whole_cycles", "^:"),
    ):
        sel = [r for r in rows if r["builder"] == builder]
        mags = [r["magnitude"] for r in sel]
        label = labels[builder]
        ax1.plot(mags, [r["long_exposure_strehl"] for r in sel], style, label=label)
        ax2.semilogy(mags, [r["frame_rate_hz"] for r in sel], style, label=label)
    ax1.set_ylabel("long-exposure Strehl")
    ax1.set_ylim(0, 1)
    ax1.grid(alpha=0.3)
    ax1.legend()
    ax2.set_ylabel("loop frame rate [Hz]")
    ax2.set_xlabel("guide star magnitude (1700 nm band)")
    ax2.grid(alpha=0.3, which="both")
    ax1.set_title("Faint stars: the fixed-count loop runs at the photon rate", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """Command line entry point."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="docs/figures", help="folder for CSV and PNG")
    parser.add_argument("--budget-mags", default="8,10,11,12,13,14")
    parser.add_argument("--faint-mags", default="13,14,15,16")
    parser.add_argument("--faint-count", type=int, default=3000)
    parser.add_argument("--cycles", type=int, default=500, help="cycles per budget run")
    parser.add_argument("--faint-cycles", type=int, default=1200, help="cycles per faint run")
    parser.add_argument("--only", choices=("budget", "faint", "latency", "imbalance"), default=None)
    parser.add_argument("--latency-mags", default="10,14", help="magnitudes of the check")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    def report(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    if args.only in (None, "budget"):
        mags = [float(m) for m in args.budget_mags.split(",")]
        rows = budget_experiment(mags, args.cycles, args.cycles // 5, report)
        write_csv(rows, out / "photon_stream_budget.csv")
        plot_budget(rows, out / "photon_stream_budget.png")
    if args.only in (None, "latency"):
        with open(out / "photon_stream_budget.csv") as handle:
            budget = list(csv.DictReader(handle))
        wanted = {float(m) for m in args.latency_mags.split(",")}
        for row in budget:
            row["magnitude"] = float(row["magnitude"])
        budget = [r for r in budget if r["magnitude"] in wanted]
        rows = latency_check(budget, args.cycles, args.cycles // 5, report)
        write_csv(rows, out / "photon_stream_latency_check.csv")
    if args.only in (None, "imbalance"):
        rows = modulation_imbalance(13.0, (1.0, 1.1, 1.25, 1.5, 2.0, 4.4, 17.6), report)
        write_csv(rows, out / "photon_stream_imbalance.csv")
    if args.only in (None, "faint"):
        mags = [float(m) for m in args.faint_mags.split(",")]
        rows = faint_experiment(
            mags, args.faint_count, args.faint_cycles, args.faint_cycles // 4, report
        )
        write_csv(rows, out / "photon_stream_faint.csv")
        plot_faint(rows, args.faint_count, out / "photon_stream_faint.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
