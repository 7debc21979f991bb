"""What produced the numbers, and the figures the issues ask for."""

from __future__ import annotations

import os
import platform

import numpy as np


def machine_info() -> dict:
    """What produced the numbers."""
    info = {
        "machine": platform.machine(),
        "processor": platform.processor(),
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
    }
    try:
        with open("/proc/cpuinfo") as handle:
            for line in handle:
                if line.startswith("model name"):
                    info["cpu_model"] = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return info


def summarise(cases: list[dict]) -> dict:
    """The figures the issues ask for, as ratios within this run."""
    wfs = [c for c in cases if c.get("case") == "wfs" and "error" not in c]
    summary: dict = {}
    unreliable = [c for c in wfs if c.get("unreliable")]
    if unreliable:  # measured again and still implausible: not reported as a figure
        summary["unreliable_cases"] = [
            {"phase_px": c["phase_px"], "points": c["points"], "why": c["unreliable"]}
            for c in unreliable
        ]
        wfs = [c for c in wfs if not c.get("unreliable")]
    paper = [c for c in wfs if c["phase_px"] == 80 and len(c["bands_nm"]) == 2]
    for c in paper:
        key = "paper_2band_" + "+".join(str(p) for p in c["points"]) + "_points"
        summary[key] = {
            "wfs_frame_ms": round(c["wfs_frame_ms"], 2),
            "ratio_to_fft_floor": round(c["ratio_to_floor"], 3),
            "ms_per_point": round(c["ms_per_point"], 4),
        }
    peers = [c for c in cases if c.get("case") == "peer"]
    ours = next((c for c in paper if c["points"] == [40, 16]), None) or (
        paper[0] if paper else None
    )
    if ours and peers:
        oopao = [
            p
            for p in peers
            if p.get("code") == "OOPAO"
            and p.get("points_choice") == "default"
            and p.get("phase_px", 80) == 80
        ]
        specula = [
            p for p in peers if p.get("code") == "SPECULA" and "PolyCrom" in str(p.get("object"))
        ]
        if oopao:
            both = sum(p.get("t_prop_ms", p.get("t_frame_ms", 0)) for p in oopao)
            summary["speedup_vs_oopao_both_bands"] = round(both / ours["wfs_frame_ms"], 2)
        if specula:
            summary["speedup_vs_specula_polycrom"] = round(
                min(p["t_frame_ms"] for p in specula) / ours["wfs_frame_ms"], 2
            )
    ours_160 = next((c for c in wfs if c["phase_px"] == 160 and len(c["bands_nm"]) == 2), None)
    oopao_160 = [
        p
        for p in peers
        if p.get("code") == "OOPAO"
        and p.get("points_choice") == "default"
        and p.get("phase_px") == 160
    ]
    if ours_160 and len(oopao_160) == 2:
        both = sum(p.get("t_prop_ms", p.get("t_frame_ms", 0)) for p in oopao_160)
        summary["speedup_vs_oopao_both_bands_160px"] = round(both / ours_160["wfs_frame_ms"], 2)
    scaling = sorted(
        (c for c in wfs if len(c["bands_nm"]) == 2 and c["points"] != [40, 16]),
        key=lambda c: c["phase_px"],
    )
    if len(scaling) > 1:
        base = scaling[0]
        summary["scaling_2band"] = [
            {
                "phase_px": c["phase_px"],
                "fft": c["fft_size"],
                "frame_ms": round(c["wfs_frame_ms"], 1),
                "relative": round(c["wfs_frame_ms"] / base["wfs_frame_ms"], 2),
                "n2logn_relative": round(
                    (c["fft_size"] ** 2 * np.log(c["fft_size"]))
                    / (base["fft_size"] ** 2 * np.log(base["fft_size"])),
                    2,
                ),
                "peak_rss_mib": round(c["peak_rss_mib"], 0),
            }
            for c in scaling
        ]
    updates = [c for c in cases if c.get("case") == "modal_gain_update" and "error" not in c]
    if updates:
        summary["modal_gain_update"] = [
            {
                "modes": c["n_modes"],
                "window_frames": c["window_frames"],
                "update_ms": round(c["update_ms"], 1),
                "fraction_of_covered_frames": round(c["fraction_of_covered_frames"], 4),
            }
            for c in updates
        ]
    for c in cases:
        if c.get("case") == "loop" and "error" not in c:
            name = c.get("label") or "+".join(f"{w:g}" for w in c["bands_nm"])
            summary["closed_loop_" + name] = {
                "seconds_per_frame": round(c["seconds_per_frame"], 4),
                "loop_over_wfs_frame": (
                    round(c["loop_over_wfs"], 3) if "loop_over_wfs" in c else None
                ),
                "interaction_matrix_s": round(c["setup_s"]["interaction_matrix_s"], 1),
                "kl_basis_s": round(c["setup_s"]["kl_basis_s"], 1),
                "strehl": round(c["long_exposure_strehl"], 3),
            }
    return summary
