"""Checks across families, run when a configuration is resolved into a plan.

Each family member checks its own keys (``from_config``); what is left here are the
combinations: a detector that cannot separate bands with a reduction that keeps them
apart, optical-gain compensation without separate bands, a basis of more modes than the
pupil has pixels, MKID bins that do not divide the bands, and the advice that does not
stop a run (sampling, fixed-count frames, frames without light).
"""

from __future__ import annotations

import math

import numpy as np

from soapy_pwfs.config.schema import SimulationConfig
from soapy_pwfs.errors import ConfigError
from soapy_pwfs.families.protocols import (
    DetectorMember,
    ModulatedSensorMember,
    PhotonCountingMember,
    WavefrontSensorMember,
)
from soapy_pwfs.families.schemes import Scheme, control_pair, scheme_key
from soapy_pwfs.physics.atmosphere import r0_at_wavelength
from soapy_pwfs.stream.builders import uses_stream

#: Smallest r0(lambda) / phase pixel for any sensing band. Measured (docs/results.md,
#: docs/model_choices.md): a loop sensing 500 nm alone at 10 cm pixels (ratio 1.2)
#: drifted by whole waves over 5000 frames, at 5 cm (2.4) it held; in the combined
#: scheme at 1.2 px the loop holds (1700 nm sees the creep) but the 500 nm band's own
#: optical gains came out at 0.55 / 0.06 (KL 16 / 305) against 0.33 / 0.39 in the paper.
MIN_R0_PER_PIXEL = 2.0

#: Detected photons per frame below which a warning says most frames will be empty.
LOW_SIGNAL_PHOTONS = 1.0


def check_families(config: SimulationConfig, detector: DetectorMember, scheme: Scheme) -> None:
    """Raise :class:`ConfigError` for members that cannot work together."""
    control = config.control
    n_bands = len(config.wfs.wavelengths_nm)
    reduction, reconstructor = scheme.reduction, scheme.reconstructor
    if not detector.separates_bands and reduction.keeps_bands_apart:
        raise ConfigError(
            scheme_key(control),
            f"a {config.detector.type} detector cannot separate bands: use 'summed' (got "
            f"{scheme.name!r} with detector.type: {config.detector.type})",
        )
    if not detector.separates_bands and len(reduction.sensed_bands(n_bands)) < n_bands:
        raise ConfigError(
            scheme_key(control),
            f"a {config.detector.type} detector sees all bands summed: use 'summed' or a "
            "single wavelength in wfs.wavelengths_nm",
        )
    if control.optical_gain_compensation != "none":
        if not (reduction.keeps_bands_apart and reconstructor.least_squares) or n_bands < 2:
            raise ConfigError(
                "control.optical_gain_compensation",
                "needs the bands kept apart: control.scheme combined or weighted with at "
                f"least two wfs.wavelengths_nm (got {scheme.name!r}, {n_bands} band(s)); "
                "or set it to none",
            )
        if control.svd_truncate_count or control.svd_rcond is not None:
            raise ConfigError(
                "control.optical_gain_compensation",
                "uses the untruncated least-squares reconstructor: set "
                "control.svd_truncate_count: 0 and control.svd_rcond: null, or set it to none",
            )
        fb = config.frame_builder
        if fb.type != "fixed_exposure" or fb.stream:
            raise ConfigError(
                "control.optical_gain_compensation",
                "runs in the frame loop only, not on the photon stream: set it to none or "
                "use frame_builder.type: fixed_exposure with stream: false",
            )


def check_stream_members(
    config: SimulationConfig, wfs: WavefrontSensorMember, detector: DetectorMember
) -> None:
    """Raise :class:`ConfigError` when the photon stream is asked of members that cannot
    give it: a detector that does not date photons, a sensor without a modulation cycle
    to cut into sub-steps (each asked by its capability,
    :mod:`soapy_pwfs.families.protocols`)."""
    fb = config.frame_builder
    if not uses_stream(config):
        return
    if not isinstance(detector, PhotonCountingMember):
        raise ConfigError(
            "detector.type",
            f"the photon stream (frame_builder.type: {fb.type}) needs a detector that dates "
            f"each photon (detector.type: {config.detector.type} does not): set "
            "detector.type: mkid or frame_builder.type: fixed_exposure with stream: false",
        )
    detector.check_photon_stream()
    if not isinstance(wfs, ModulatedSensorMember):
        raise ConfigError(
            "frame_builder.type",
            f"the photon stream cuts a modulation cycle into sub-steps; wfs.type: "
            f"{config.wfs.type} has none: use frame_builder.type: fixed_exposure",
        )


def check_modal_gains(config: SimulationConfig) -> None:
    """``control.modal_gains: optimized`` needs frames of the frame model and a gain; an
    optical-gain probe is that of optimized gains without on-line compensation."""
    ctl = config.control
    dither_default = type(ctl).__dataclass_fields__["optical_gain_dither_nm"].default
    if ctl.optical_gain_probe != "ideal" or ctl.optical_gain_dither_nm != dither_default:
        key = (
            "control.optical_gain_probe"
            if ctl.optical_gain_probe != "ideal"
            else "control.optical_gain_dither_nm"
        )
        if ctl.modal_gains != "optimized":
            raise ConfigError(
                key, "gives the optical gains of control.modal_gains: optimized; set that too"
            )
        if ctl.optical_gain_compensation != "none":
            raise ConfigError(
                key,
                "the on-line optical-gain compensation gives the optical gains already: "
                "set control.optical_gain_compensation: none to use a probe",
            )
        if ctl.optical_gain_probe != "dither" and key == "control.optical_gain_dither_nm":
            raise ConfigError(key, "is the dither probe's: set control.optical_gain_probe: dither")
    if ctl.modal_gains != "optimized":
        return
    fb = config.frame_builder
    if fb.type != "fixed_exposure" or fb.stream:
        raise ConfigError(
            "control.modal_gains",
            "optimized gains run in the frame loop, not on the photon stream: set it to "
            "fixed or use frame_builder.type: fixed_exposure with stream: false",
        )
    if ctl.gain <= 0:
        raise ConfigError(
            "control.gain",
            "is the bootstrap gain of control.modal_gains: optimized and must be > 0",
        )


def modal_gain_warnings(config: SimulationConfig) -> list[str]:
    """Optimised gains that never update in this run."""
    ctl = config.control
    if ctl.modal_gains == "optimized" and config.loop.frames < ctl.gain_bootstrap_frames:
        return [
            f"control.gain_bootstrap_frames: the first gain update comes after "
            f"{ctl.gain_bootstrap_frames} frames, beyond loop.frames ({config.loop.frames}): "
            "the whole run is at control.gain; lower it or run longer"
        ]
    return []


def check_modes(config: SimulationConfig, n_phase: int) -> None:
    """Refuse a modal basis the pupil cannot represent."""
    n_pupil = math.pi / 4 * n_phase**2 * (1 - config.telescope.central_obstruction**2)
    if config.dm.n_modes >= 0.5 * n_pupil:
        raise ConfigError(
            "dm.n_modes",
            f"{config.dm.n_modes} modes cannot be represented on ~{n_pupil:.0f} pupil pixels; "
            "raise the phase sampling (wfs.oversampling for a pyramid) or lower dm.n_modes",
        )
    if config.dm.basis == "actuator_kl":
        check_actuators(config, n_phase)


def check_actuators(config: SimulationConfig, n_phase: int) -> None:
    """Refuse an actuator mirror too coarse for its modes or too fine for the pixels."""
    from soapy_pwfs.physics.dm_actuators import actuator_positions, default_actuators_across

    d = config.dm
    across = d.actuators_across or default_actuators_across(d.n_modes)
    key = "dm.actuators_across" if d.actuators_across else "dm.n_modes"
    pitch_px = n_phase / (across - 1) if across > 1 else 0.0
    if across < 3:
        raise ConfigError(key, f"the mirror needs >= 3 actuators across (got {across})")
    if pitch_px < 2.0:
        raise ConfigError(
            key,
            f"{across} actuators across {n_phase} phase px put {pitch_px:.2f} px between "
            "actuators; influence functions need >= 2: lower dm.actuators_across or raise "
            "the phase sampling",
        )
    positions, _ = actuator_positions(
        across, config.telescope.diameter_m, config.telescope.central_obstruction
    )
    r = np.hypot(positions[:, 0], positions[:, 1])
    radius = config.telescope.diameter_m / 2
    inner = config.telescope.central_obstruction * radius
    in_pupil = int(np.sum((r <= radius) & (r >= inner)))
    if d.n_modes >= in_pupil:
        raise ConfigError(
            "dm.n_modes",
            f"{d.n_modes} modes need more than the {in_pupil} actuators inside the pupil "
            f"({across} across); raise dm.actuators_across or leave it 0 (automatic)",
        )


def band_groups(config: SimulationConfig, detector: DetectorMember) -> np.ndarray | None:
    """Measured bin of each simulated band (``dispersion.measured_bands`` contiguous
    equal groups), or None.

    Raises
    ------
    ConfigError
        When the bins do not divide the bands, the detector cannot separate bands, or
        ``control.band`` names a bin that does not exist.
    """
    count = config.dispersion.measured_bands
    if count is None:
        return None
    n = len(config.wfs.wavelengths_nm)
    if not detector.separates_bands:
        raise ConfigError(
            "dispersion.measured_bands",
            f"a {config.detector.type} detector sums every band into one image: remove "
            "it (or use detector.type: mkid)",
        )
    if count > n or n % count:
        divisors = [d for d in range(1, n + 1) if n % d == 0]
        raise ConfigError(
            "dispersion.measured_bands",
            f"must divide the number of bands ({n}) into equal groups: one of {divisors} "
            f"(got {count})",
        )
    if control_pair(config.control)[0] == "single" and config.control.band >= count:
        raise ConfigError(
            "control.band", f"must be < dispersion.measured_bands ({count}) for single"
        )
    return np.arange(n) // (n // count)


def sampling_warnings(
    config: SimulationConfig, wfs: WavefrontSensorMember, scheme: Scheme
) -> list[str]:
    """Advice that does not stop a run: a sensing band too coarsely sampled for its r0.

    Every band the scheme senses with needs r0(lambda) >= ``MIN_R0_PER_PIXEL`` phase
    pixels, whatever the scheme: alone, a short band lets the loop creep by whole waves;
    beside a longer band, the loop holds but the short band's slopes (and its optical
    gains) come from an aliased, phase-wrapped regime.
    """
    waves = wfs.sensed_wavelengths_nm()
    bands = [waves[i] for i in scheme.reduction.sensed_bands(len(waves))]
    pixel_m = config.telescope.diameter_m / wfs.n_phase
    r0_500 = config.atmosphere.r0_500nm_m
    ratios = {w: r0_at_wavelength(r0_500, w) / pixel_m for w in bands}
    coarse = {w: r for w, r in ratios.items() if r < MIN_R0_PER_PIXEL}
    if not coarse:
        return []
    worst = min(coarse, key=coarse.get)
    listing = ", ".join(f"r0({w:g} nm) = {r:.1f}" for w, r in sorted(coarse.items()))
    if len(coarse) == len(ratios):
        effect = "a loop sensing only there drifts by whole waves over thousands of frames"
    else:
        effect = (
            f"the loop holds on the longer bands, but the {worst:g} nm slopes and optical "
            "gains come from an undersampled, phase-wrapped regime"
        )
    needed_pixel_m = r0_at_wavelength(r0_500, min(bands)) / MIN_R0_PER_PIXEL
    return [
        f"{wfs.sampling_key}: {listing} phase pixels (< {MIN_R0_PER_PIXEL:g}); {effect}. "
        + wfs.sampling_fix(needed_pixel_m)
    ]


def flux_warnings(
    config: SimulationConfig, detected: np.ndarray, detector: DetectorMember
) -> list[str]:
    """A warning when frames will carry (almost) no signal (``detected``: photons per band)."""
    total = float(np.sum(detected))
    if total >= LOW_SIGNAL_PHOTONS:
        return []
    source = (
        "photometry.photons_per_frame"
        if config.photometry.photons_per_frame is not None
        else f"magnitude {config.photometry.magnitude:g}"
    )
    background = "; dark and hot-pixel counts will still drive the loop"
    return [
        f"photometry: {total:.3g} detected photons per frame expected ({source}): most "
        "frames carry no signal; on a frame without "
        "counts the slopes are 0 and the loop holds its command"
        + (background if detector.has_background else "")
    ]
