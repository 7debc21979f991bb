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


# --- what a configuration's plan says about its photons and spectrum (the plan computes
# them once; these read it, for tests written against a configuration)


def photons_for(config):
    """Mean photons per frame per band of a configuration (its plan's)."""
    from soapy_pwfs.assembly import resolve

    return resolve(config).photons_per_band


def spectral_sampling_for(config):
    """The weighted wavelength samples of a configuration's plan (None: one per band)."""
    from soapy_pwfs.assembly import resolve

    return resolve(config).sampling


def spectral_channels_for(config):
    """The MKID channels (true spectra of the samples) of a configuration's plan."""
    from soapy_pwfs.assembly import resolve

    return resolve(config).channels


def sample_photons_for(config):
    """(sampling, photons per band, photons per sample) of a configuration's plan."""
    from soapy_pwfs.assembly import resolve

    plan = resolve(config)
    band, sampling = plan.photons_per_band, plan.sampling
    if sampling is None:
        return None, band, band.copy()
    return sampling, band, band[sampling.band_of_sample] * sampling.weights
