"""What the paper campaign's full profile costs on this machine (issue 9).

Times one short closed loop of every distinct kind of run in the full profiles of the
paper's sweep definitions (a *kind*: the variant's configuration without the x value
and the seed -- photon noise does not change the cost of a frame), then counts the
distinct runs of the campaign (runs that several definitions share are counted once)
and multiplies::

    python benchmarks/campaign_cost.py                  # time and tally, ~5 min
    python benchmarks/campaign_cost.py --tally-only     # tally from the last timing

Writes ``benchmarks/results/campaign_cost.json``. Run it on an otherwise idle machine:
the per-frame times are wall clock.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULT = ROOT / "benchmarks" / "results" / "campaign_cost.json"
DEFINITIONS = sorted((ROOT / "conf" / "paper").glob("fig*_*.yaml"))


def campaign_points(profile: str = "full"):
    """Every distinct run of the profile: fingerprint -> (kind, frames, definitions)."""
    from soapy_pwfs.experiments.paper_definition import load_paper_figure
    from soapy_pwfs.experiments.paper_sweep import paper_sweep_points

    runs: dict[str, dict] = {}
    for path in DEFINITIONS:
        fig = load_paper_figure(path, profile)
        if fig.kind != "sweep":
            continue
        for fp, (curve, config) in paper_sweep_points(fig).items():
            entry = runs.setdefault(
                fp, {"kind": curve_kind(config), "frames": config.loop.frames, "in": []}
            )
            entry["in"].append(f"{fig.name}:{curve}")
    return runs


def curve_kind(config) -> str:
    """A label for what a frame of this configuration costs."""
    bands = "+".join(f"{w:g}" for w in config.wfs.wavelengths_nm)
    return f"{bands} nm, {config.wfs.modulation_arcsec:g} as, {config.control.scheme}"


def time_kinds(kinds: dict[str, object], frames: int) -> dict[str, float]:
    """Seconds per closed-loop frame of one configuration of each kind."""
    from soapy_pwfs.config.loader import apply_override, config_from_dict, config_to_dict
    from soapy_pwfs.loop import Simulation

    out = {}
    for kind, config in kinds.items():
        data = config_to_dict(config)
        apply_override(data, "loop.frames", frames)
        apply_override(data, "loop.burn_in_frames", frames // 5)
        sim = Simulation(config_from_dict(data))
        sim.run(frames=5)  # plans, JIT, first screen rows
        t0 = time.perf_counter()
        result = sim.run(modal_telemetry=False)  # as a sweep point runs
        out[kind] = result.seconds_per_frame
        print(
            f"{kind}: {1e3 * result.seconds_per_frame:.1f} ms/frame "
            f"({time.perf_counter() - t0:.1f} s)",
            flush=True,
        )
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=150)
    parser.add_argument("--tally-only", action="store_true")
    args = parser.parse_args()
    from soapy_pwfs.experiments.paper_definition import load_paper_figure
    from soapy_pwfs.experiments.paper_sweep import paper_sweep_points

    runs = campaign_points()
    previous: dict = {}
    if args.tally_only:
        previous = json.loads(RESULT.read_text())
        timing = previous["seconds_per_frame"]
        args.frames = previous["frames_timed"]
    else:
        examples = {}
        for path in DEFINITIONS:
            fig = load_paper_figure(path, "full")
            if fig.kind == "sweep":
                for _, (_, config) in paper_sweep_points(fig).items():
                    examples.setdefault(curve_kind(config), config)
        timing = time_kinds(examples, args.frames)
    by_kind: dict[str, dict] = {}
    for entry in runs.values():
        k = by_kind.setdefault(entry["kind"], {"runs": 0, "frames": 0})
        k["runs"] += 1
        k["frames"] += entry["frames"]
    total_s = 0.0
    print(f"\n{'kind':<34} {'runs':>5} {'frames':>8} {'ms/frame':>9} {'hours':>6}")
    for kind, k in sorted(by_kind.items()):
        k["seconds_per_frame"] = timing[kind]
        k["hours"] = k["frames"] * timing[kind] / 3600
        total_s += k["frames"] * timing[kind]
        print(
            f"{kind:<34} {k['runs']:>5} {k['frames']:>8} {1e3 * timing[kind]:>9.1f} "
            f"{k['hours']:>6.2f}"
        )
    shared = sum(len(e["in"]) > 1 for e in runs.values())
    print(
        f"total: {len(runs)} distinct runs ({shared} shared by two or more definitions), "
        f"{sum(e['frames'] for e in runs.values())} frames, {total_s / 3600:.2f} h serial"
    )
    RESULT.parent.mkdir(parents=True, exist_ok=True)
    RESULT.write_text(
        json.dumps(
            {
                "machine": {
                    "cpus": __import__("os").cpu_count(),
                    "python": platform.python_version(),
                    "processor": platform.processor() or platform.machine(),
                },
                "date": previous["date"] if args.tally_only else time.strftime("%Y-%m-%d %H:%M"),
                "frames_timed": args.frames,
                "seconds_per_frame": timing,
                "kinds": by_kind,
                "distinct_runs": len(runs),
                "shared_runs": shared,
                "total_hours_serial": total_s / 3600,
            },
            indent=1,
        )
    )


if __name__ == "__main__":
    main()
