"""Derived quantities of a configuration (what ``soapy_pwfs info`` prints)."""

from __future__ import annotations

import math

from soapy_pwfs.assembly.plan import Plan
from soapy_pwfs.atmosphere import r0_at_wavelength
from soapy_pwfs.config.schema import SimulationConfig


def derived_quantities(plan: Plan) -> dict:
    """Sampling, per-band optics and photometry implied by a configuration's plan.

    Returns
    -------
    dict
        ``sampling`` (the sensor's grids: for the pyramid phase/detector/FFT sizes,
        focal sampling and field), ``bands`` (one dict per band: wavelength, r0, the
        sensor's per-band numbers — for the pyramid lambda/D, modulation radius and
        points —, photons per frame, R) and ``science`` (r0 and D/r0 at the science
        band).
    """
    config = plan.config
    wfs = config.wfs
    described = plan.wfs.describe()
    resolving_powers = plan.detector.resolving_power_per_band(wfs.wavelengths_nm)
    bands = []
    for i, (w, own) in enumerate(zip(wfs.wavelengths_nm, described["bands"], strict=True)):
        bands.append(
            {
                "wavelength_nm": w,
                "r0_m": r0_at_wavelength(config.atmosphere.r0_500nm_m, w),
                **own,
                "photons_per_frame": float(plan.photons_per_band[i]),
                "resolving_power": None if resolving_powers is None else resolving_powers[i],
            }
        )
    sci = config.science.wavelength_nm
    d = config.telescope.diameter_m
    return {
        "sampling": {
            **described["sampling"],
            "numerics_profile": config.numerics.profile,
        },
        "bands": bands,
        "science": {
            "wavelength_nm": sci,
            "r0_m": r0_at_wavelength(config.atmosphere.r0_500nm_m, sci),
            "d_over_r0": d / r0_at_wavelength(config.atmosphere.r0_500nm_m, sci),
        },
        "dm_modes": config.dm.n_modes,
        "fitting_error_budget": fitting_servo_budget(config),
    }


def fitting_servo_budget(config: SimulationConfig) -> dict:
    """A simple error budget at the science wavelength (rad^2 and expected Strehl).

    Fitting: ``0.2944 N^(-sqrt(3)/2) (D/r0)^(5/3)`` (Noll 1976, Kolmogorov, N modes).
    Servo: ``(f_G / f_c)^(5/3)`` with the Greenwood frequency ``0.427 v / r0`` and the
    integrator bandwidth ``f_c = g f_s / (2 pi (1 + delay))`` (a rough 0 dB crossing).
    Photon noise and aliasing are not included. It is an estimate, not a bound: the
    simulated loops beat it (0.885-0.89 against 0.825 for the shipped configurations at
    magnitude 8), because a von Karman screen sampled at a finite pixel scale carries
    less high-order power than the Kolmogorov asymptote counts.
    """
    sci = config.science.wavelength_nm
    r0 = r0_at_wavelength(config.atmosphere.r0_500nm_m, sci)
    d = config.telescope.diameter_m
    n = config.dm.n_modes
    fitting = 0.2944 * n ** (-math.sqrt(3) / 2) * (d / r0) ** (5 / 3)
    layers = config.atmosphere.layers
    v_eff = sum(layer.fraction * layer.wind_speed_m_s ** (5 / 3) for layer in layers) ** (3 / 5)
    f_g = 0.427 * v_eff / r0
    ctl = config.control
    f_c = ctl.gain * config.loop.frame_rate_hz / (2 * math.pi * (1 + ctl.delay_frames))
    servo = (f_g / f_c) ** (5 / 3) if f_c > 0 else float("inf")
    return {
        "fitting_rad2": fitting,
        "servo_rad2": servo,
        "strehl_expected": math.exp(-(fitting + servo)),
        "greenwood_hz": f_g,
        "bandwidth_hz": f_c,
    }
