"""Derived quantities of a configuration (what ``soapy_pwfs info`` prints)."""

from __future__ import annotations

import math

from soapy_pwfs.assembly.plan import Plan, resolve
from soapy_pwfs.config.schema import SimulationConfig
from soapy_pwfs.families.protocols import EnergyResolvingMember
from soapy_pwfs.physics.atmosphere import r0_at_wavelength


def derived_quantities(plan: Plan | SimulationConfig) -> dict:
    """Sampling, per-band optics and photometry implied by a configuration's plan.

    ``plan``: a plan, or a configuration (resolved here).

    Returns
    -------
    dict
        ``sampling`` (the sensor's grids: for the pyramid phase/detector/FFT sizes,
        focal sampling and field), ``bands`` (one dict per band: wavelength, r0, the
        sensor's per-band numbers — for the pyramid lambda/D, modulation radius and
        points —, photons per frame, R), ``science`` (r0 and D/r0 at the science
        band); with wavelength samples their counts, wavelengths and points, and for an
        energy-resolving detector ``band_confusion`` (rows = true band, columns =
        measured bin).
    """
    if not isinstance(plan, Plan):
        plan = resolve(plan)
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
    broadband = {k: v for k, v in described.items() if k not in ("sampling", "bands")}
    if isinstance(plan.detector, EnergyResolvingMember):
        broadband["band_confusion"] = plan.detector.band_confusion(plan.channels)
    return broadband | {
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
        "detector": detector_realism(plan),
    }


def detector_realism(plan: Plan) -> dict:
    """The detector as a result of record states it: type, preset, QE of each band (the
    curve's where there is one), the array's format and frame-rate limits, and what its
    member says makes it less than ideal (:meth:`DetectorMember.realism`)."""
    det = plan.config.detector
    return {
        "type": det.type,
        "preset": det.preset,
        "quantum_efficiency_per_band": [float(q) for q in plan.quantum_efficiency],
        "quantum_efficiency_curve": det.quantum_efficiency_curve,
        "format_px": None if det.format_px is None else list(det.format_px),
        "max_frame_rate_hz": None if math.isinf(det.max_frame_rate_hz) else det.max_frame_rate_hz,
        **plan.detector.realism(),
    }


def fitting_servo_budget(config: SimulationConfig) -> dict:
    """A simple error budget at the science wavelength (rad^2 and expected Strehl).

    Fitting: ``0.2944 N^(-sqrt(3)/2) (D/r0)^(5/3)`` (Noll 1976, Kolmogorov, N modes).
    An actuator mirror's own limit, ``0.28 (pitch/r0)^(5/3)``, is never the larger: it
    has at least as many actuators in the pupil as modes (refused otherwise), and N
    actuators fit about as N modes do (0.229 N^-0.83 against 0.294 N^-0.87).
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


def _mirror_text(config: SimulationConfig) -> str:
    if config.dm.basis != "actuator_kl":
        return ""
    from soapy_pwfs.physics.dm_actuators import default_actuators_across

    across = config.dm.actuators_across or default_actuators_across(config.dm.n_modes)
    return f" of a {across}-across actuator mirror"


def _resolving_power_text(value) -> str:
    if value is None:
        return "-"  # a detector without energy resolution
    return "inf" if value == float("inf") else f"{value:.1f}"


def info_lines(plan: Plan, info: dict, source: str) -> list[str]:
    """The text of ``soapy_pwfs info`` for ``info = derived_quantities(plan)``."""
    config = plan.config
    s = info["sampling"]
    lines = [f"config: {source}  ({config.name})"]
    if "fft_size_px" in s:  # the pyramid's grids
        lines += [
            f"sampling: {s['phase_px_across_pupil']} phase px across the pupil "
            f"({s['phase_pixel_m'] * 100:.1f} cm), {s['detector_pupil_px']} detector px per "
            f"pupil, detector {s['detector_frame_px']}x{s['detector_frame_px']}, FFT "
            f"{s['fft_size_px']}^2",
            f"focal plane: {s['focal_px_per_lambda_over_d']:.2f} px per lambda/D, field "
            f"{s['focal_field_lambda_over_d']:g} lambda/D across (every band)",
            f"modulation: {config.wfs.modulation_arcsec:g} arcsec on sky",
            f"{'band nm':>8} {'r0 m':>7} {'l/D mas':>8} {'mod l/D':>8} {'points':>6} "
            f"{'photons/frame':>14} {'R':>6}",
        ]
        for b in info["bands"]:
            lines.append(
                f"{b['wavelength_nm']:8.0f} {b['r0_m']:7.3f} "
                f"{b['lambda_over_d_arcsec'] * 1e3:8.2f} {b['modulation_lambda_over_d']:8.2f} "
                f"{b['modulation_points']:6d} {b['photons_per_frame']:14.4g} "
                f"{_resolving_power_text(b['resolving_power']):>6}"
            )
    else:  # another wavefront sensor: its own sampling numbers, as it names them
        own = ", ".join(f"{k} {v:g}" if isinstance(v, float) else f"{k} {v}" for k, v in s.items())
        lines += [
            f"sampling ({config.wfs.type}): {own}",
            f"{'band nm':>8} {'r0 m':>7} {'photons/frame':>14} {'R':>6}",
        ]
        for b in info["bands"]:
            lines.append(
                f"{b['wavelength_nm']:8.0f} {b['r0_m']:7.3f} {b['photons_per_frame']:14.4g} "
                f"{_resolving_power_text(b['resolving_power']):>6}"
            )
    sci = info["science"]
    budget = info["fitting_error_budget"]
    lines += [
        f"science: {sci['wavelength_nm']:g} nm, r0 {sci['r0_m']:.3f} m, "
        f"D/r0 {sci['d_over_r0']:.1f}; "
        f"{info['dm_modes']} KL modes{_mirror_text(config)}: "
        f"fitting {budget['fitting_rad2']:.3f} rad^2, servo "
        f"{budget['servo_rad2']:.3f} rad^2 -> Strehl ~{budget['strehl_expected']:.3f} "
        "(Kolmogorov budget without noise or aliasing; a simulated loop with a finite "
        "outer scale and phase sampling usually does better)",
        f"scheme: {plan.scheme.name}, detector: {config.detector.type}, "
        f"gain {config.control.gain:g}, delay {config.control.delay_frames} frame(s)",
        "detector realism: " + _realism_text(info["detector"]),
    ]
    return lines


def _realism_text(realism: dict) -> str:
    """``key value`` pairs of the detector's realism, QE per band first."""
    qe = "/".join(f"{q:.3g}" for q in realism["quantum_efficiency_per_band"])
    rest = [
        f"{k} {v:g}" if isinstance(v, float) else f"{k} {v}"
        for k, v in realism.items()
        if k not in ("type", "quantum_efficiency_per_band") and v is not None
    ]
    return ", ".join([f"QE per band {qe}", *rest])
