"""Checks that span several keys, run before anything expensive is built."""

from __future__ import annotations

import itertools
import math

from soapy_pwfs.config.schema import SimulationConfig
from soapy_pwfs.control.schemes import control_scheme, scheme_key
from soapy_pwfs.errors import ConfigError, ParameterError
from soapy_pwfs.families import detector_member

#: Where a parameter name raised by a component lives in the YAML.
PARAMETER_KEYS = {
    "detector_pupil_px": "wfs.detector_pupil_px",
    "oversampling": "wfs.oversampling",
    "pupil_separation_px": "wfs.pupil_separation_px",
    "detector_size_px": "wfs.pupil_separation_px",
    "focal_sampling": "wfs.focal_sampling",
    "pupil_edge": "wfs.pupil_edge",
    "modulation_arcsec": "wfs.modulation_arcsec",
    "n_modulation_points": "wfs.modulation_points",
    "wavelengths_nm": "wfs.wavelengths_nm",
    "central_obstruction": "telescope.central_obstruction",
    "n_modes": "dm.n_modes",
    "magnitude": "photometry.magnitude",
    "svd_truncate_count": "control.svd_truncate_count",
}


def config_key(parameter: str) -> str:
    """YAML key for a component parameter name."""
    return PARAMETER_KEYS.get(parameter, parameter)


def band_widths_nm(config: SimulationConfig) -> tuple[float, ...]:
    """Band widths (one per band since the loader), defaulting to 10 % of each centre."""
    widths = config.wfs.bandwidths_nm
    if widths is None:
        return tuple(0.1 * w for w in config.wfs.wavelengths_nm)
    return widths


def validate(config: SimulationConfig) -> None:
    """Raise :class:`ConfigError` for any inconsistent combination of keys."""
    from soapy_pwfs.config.derived import wfs_band_modulations, wfs_geometry

    wfs = config.wfs
    waves = wfs.wavelengths_nm
    n_bands = len(waves)
    if any(b <= a for a, b in itertools.pairwise(waves)):
        raise ConfigError(
            "wfs.wavelengths_nm",
            f"bands must be strictly increasing with no repeats (got {list(waves)})",
        )
    widths = band_widths_nm(config)
    for i in range(n_bands - 1):
        upper = waves[i] + widths[i] / 2
        lower = waves[i + 1] - widths[i + 1] / 2
        if upper > lower:
            raise ConfigError(
                "wfs.bandwidths_nm",
                f"bands {waves[i]:g} and {waves[i + 1]:g} nm overlap ({upper:g} > {lower:g} nm);"
                " narrow them or move the centres apart",
            )
    for w, dw in zip(waves, widths, strict=True):
        if dw >= 2 * w:
            raise ConfigError("wfs.bandwidths_nm", f"width {dw:g} nm of band {w:g} nm reaches 0 nm")

    try:
        geometry = wfs_geometry(config)
    except ParameterError as exc:
        raise ConfigError(config_key(exc.parameter), exc.reason) from None

    try:  # the modulation circle of every band must fit the focal field
        wfs_band_modulations(config, geometry, require_fit=True)
    except ParameterError as exc:
        raise ConfigError(config_key(exc.parameter), exc.reason) from None

    fractions = [layer.fraction for layer in config.atmosphere.layers]
    if abs(sum(fractions) - 1.0) > 1e-6:
        raise ConfigError(
            "atmosphere.layers",
            f"layer fractions must sum to 1 (got {sum(fractions):.6g} from {fractions})",
        )
    if config.loop.burn_in_frames >= config.loop.frames:
        raise ConfigError(
            "loop.burn_in_frames",
            f"must be smaller than loop.frames ({config.loop.frames}) "
            f"(got {config.loop.burn_in_frames})",
        )
    _validate_families(config)
    photometry = config.photometry
    if photometry.model == "blackbody" and photometry.temperature_k is None:
        raise ConfigError("photometry.temperature_k", "is required by the blackbody model")
    if photometry.model != "blackbody" and photometry.temperature_k is not None:
        raise ConfigError(
            "photometry.temperature_k", "is only used by the blackbody model: remove it"
        )
    if not math.isfinite(photometry.magnitude):
        raise ConfigError("photometry.magnitude", "must be finite")
    n_pupil = math.pi / 4 * geometry.n_phase**2 * (1 - config.telescope.central_obstruction**2)
    if config.dm.n_modes >= 0.5 * n_pupil:
        raise ConfigError(
            "dm.n_modes",
            f"{config.dm.n_modes} modes cannot be represented on ~{n_pupil:.0f} pupil pixels; "
            "raise wfs.oversampling or lower dm.n_modes",
        )
    from soapy_pwfs.stream.builders import validate_frame_builder

    validate_frame_builder(config)
    from soapy_pwfs.config.dispersion import validate_dispersion

    validate_dispersion(config)


def _validate_families(config: SimulationConfig) -> None:
    """Each family member checks its own keys; then the combinations across families."""
    detector = detector_member(config)
    scheme = control_scheme(config)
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


#: Smallest r0(lambda) / phase pixel for any sensing band. Measured (docs/results.md,
#: docs/model_choices.md): a loop sensing 500 nm alone at 10 cm pixels (ratio 1.2)
#: drifted by whole waves over 5000 frames, at 5 cm (2.4) it held; in the combined
#: scheme at 1.2 px the loop holds (1700 nm sees the creep) but the 500 nm band's own
#: optical gains came out at 0.55 / 0.06 (KL 16 / 305) against 0.33 / 0.39 in the paper.
MIN_R0_PER_PIXEL = 2.0


def required_oversampling(config: SimulationConfig) -> int:
    """Smallest ``wfs.oversampling`` giving every sensing band r0 >= MIN_R0_PER_PIXEL px."""
    from soapy_pwfs.atmosphere import r0_at_wavelength

    wfs = config.wfs
    shortest = min(_sensing_bands(config))
    r0 = r0_at_wavelength(config.atmosphere.r0_500nm_m, shortest)
    return max(
        1,
        math.ceil(
            MIN_R0_PER_PIXEL * config.telescope.diameter_m / r0 / wfs.detector_pupil_px - 1e-9
        ),
    )


def _sensing_bands(config: SimulationConfig) -> list[float]:
    waves = config.wfs.wavelengths_nm
    return [waves[i] for i in control_scheme(config).reduction.sensed_bands(len(waves))]


def sampling_warnings(config: SimulationConfig) -> list[str]:
    """Advice that does not stop a run: a sensing band too coarsely sampled for its r0.

    Every band the scheme senses with needs r0(lambda) >= ``MIN_R0_PER_PIXEL`` phase
    pixels, whatever the scheme: alone, a short band lets the loop creep by whole waves;
    beside a longer band, the loop holds but the short band's slopes (and its optical
    gains) come from an aliased, phase-wrapped regime.
    """
    from soapy_pwfs.atmosphere import r0_at_wavelength
    from soapy_pwfs.stream.builders import frame_builder_warnings

    stream_warnings = frame_builder_warnings(config)
    wfs = config.wfs
    pixel_m = config.telescope.diameter_m / (wfs.detector_pupil_px * wfs.oversampling)
    bands = _sensing_bands(config)
    ratios = {w: r0_at_wavelength(config.atmosphere.r0_500nm_m, w) / pixel_m for w in bands}
    coarse = {w: r for w, r in ratios.items() if r < MIN_R0_PER_PIXEL}
    if not coarse:
        return stream_warnings
    worst = min(coarse, key=coarse.get)
    needed = required_oversampling(config)
    listing = ", ".join(f"r0({w:g} nm) = {r:.1f}" for w, r in sorted(coarse.items()))
    if len(coarse) == len(ratios):
        effect = "a loop sensing only there drifts by whole waves over thousands of frames"
    else:
        effect = (
            f"the loop holds on the longer bands, but the {worst:g} nm slopes and optical "
            "gains come from an undersampled, phase-wrapped regime"
        )
    return [
        f"wfs.oversampling: {listing} phase pixels (< {MIN_R0_PER_PIXEL:g}); {effect}. "
        f"Use wfs.oversampling >= {needed} for results of record.",
        *stream_warnings,
    ]
