"""Small configurations shared by the loop tests (seconds to run)."""

from __future__ import annotations

import copy

SMALL = {
    "name": "small",
    "telescope": {"diameter_m": 2.0, "central_obstruction": 0.14},
    "atmosphere": {
        "r0_500nm_m": 0.12,
        "L0_m": 25.0,
        "layers": [{"fraction": 1.0, "wind_speed_m_s": 5.0}],
    },
    "wfs": {
        "wavelengths_nm": [1700.0],
        "detector_pupil_px": 16,
        "oversampling": 2,
        "modulation_arcsec": 0.3,
    },
    "dm": {"n_modes": 40},
    "photometry": {"magnitude": 5.0},
    "control": {"scheme": "single"},
    "loop": {"frames": 150, "burn_in_frames": 50},
    "output": {"save_modal_telemetry": False},
}


def small(**sections) -> dict:
    """SMALL with some sections updated (dicts merged one level deep)."""
    out = copy.deepcopy(SMALL)
    for key, value in sections.items():
        if isinstance(value, dict):
            out.setdefault(key, {}).update(value)
        else:
            out[key] = value
    return out
