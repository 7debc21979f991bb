"""Turn a validated configuration into components (the one builder of DESIGN section 1).

Expensive set-up products (KL basis, interaction matrices) are cached on disk under
:func:`~soapy_pwfs.cache.default_cache_dir` (``$SOAPY_PWFS_CACHE`` or
``~/.cache/soapy_pwfs``), keyed by a hash of exactly the configuration items they
depend on. Delete the folder (or run ``soapy_pwfs cache --clear``) to clear it.
"""

from __future__ import annotations

import json
import logging
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from soapy_pwfs._version import __version__
from soapy_pwfs.atmosphere import Atmosphere, Layer
from soapy_pwfs.cache import DiskCache, hash_inputs
from soapy_pwfs.config.dispersion import band_groups, band_pupil_offsets
from soapy_pwfs.config.schema import SimulationConfig
from soapy_pwfs.config.validate import band_widths_nm, config_key
from soapy_pwfs.control.reconstructor import ControlMatrix, mmse_control_matrix, svd_control_matrix
from soapy_pwfs.control.schemes import make_scheme
from soapy_pwfs.detectors.ccd import CCDDetector
from soapy_pwfs.detectors.mkid import MKIDDetector
from soapy_pwfs.dm import ModalDM, make_kl_modes
from soapy_pwfs.errors import ConfigError, ParameterError
from soapy_pwfs.optics.fft import FFTBackend
from soapy_pwfs.optics.geometry import circular_pupil, make_geometry
from soapy_pwfs.optics.polychromatic import PolychromaticPyramid
from soapy_pwfs.optics.pyramid import default_modulation_points, modulation_radius_lambda_over_d
from soapy_pwfs.photometry import photons_per_frame
from soapy_pwfs.science import ScienceCamera
from soapy_pwfs.sensor import ProgressCallback, PyramidSensor

log = logging.getLogger(__name__)


def _hash(payload: Any) -> str:
    return hash_inputs(payload)


def photons_for(config: SimulationConfig) -> np.ndarray:
    """Mean photons per frame per band entering the WFS."""
    phot = config.photometry
    waves = config.wfs.wavelengths_nm
    if phot.photons_per_frame is not None:
        values = phot.photons_per_frame
        return np.array(values * len(waves) if len(values) == 1 else values, dtype=float)
    try:
        return photons_per_frame(
            phot.magnitude,
            waves,
            band_widths_nm(config),
            model=phot.model,
            diameter_m=config.telescope.diameter_m,
            central_obstruction=config.telescope.central_obstruction,
            frame_time_s=1.0 / config.loop.frame_rate_hz,
            throughput=phot.throughput,
            temperature_k=phot.temperature_k,
            reference_band=phot.reference_band,
        )
    except ParameterError as exc:
        raise ConfigError(f"photometry.{exc.parameter}", exc.reason) from None


@dataclass
class Components:
    """Everything a simulation is made of."""

    config: SimulationConfig
    pupil: np.ndarray
    pyramid: PolychromaticPyramid
    detector: Any
    sensor: PyramidSensor
    dm: ModalDM
    atmosphere: Atmosphere
    science: ScienceCamera
    interaction: np.ndarray
    control: ControlMatrix
    photons_per_band: np.ndarray
    timings_s: dict[str, float]


def build_detector(config: SimulationConfig, shape: tuple[int, int]):
    """MKID or CCD detector from the configuration."""
    det = config.detector
    frame_time = 1.0 / config.loop.frame_rate_hz
    qe = det.quantum_efficiency
    qe_value = qe[0] if len(qe) == 1 else list(qe)
    try:
        if det.type == "ccd":
            return CCDDetector(
                shape, frame_time, read_noise_e=det.read_noise_e, quantum_efficiency=qe_value
            )
        return MKIDDetector(
            shape,
            config.wfs.wavelengths_nm,
            frame_time,
            resolving_power=det.resolving_power,
            reference_wavelength_nm=det.reference_wavelength_nm,
            resolution_scaling=det.resolution_scaling,
            band_widths_nm=band_widths_nm(config),
            dead_time_us=det.dead_time_us,
            pixel_yield=det.pixel_yield,
            quantum_efficiency=qe_value,
            hot_pixel_fraction=det.hot_pixel_fraction,
            hot_pixel_rate_hz=det.hot_pixel_rate_hz,
            dark_count_rate_hz=det.dark_count_rate_hz,
            rng=np.random.default_rng(det.map_seed),
        )
    except ValueError as exc:
        raise ConfigError("detector", str(exc)) from None


def build_optics(config: SimulationConfig) -> tuple[np.ndarray, PolychromaticPyramid]:
    """Pupil and polychromatic pyramid."""
    wfs, num = config.wfs, config.numerics
    try:
        geometry = make_geometry(
            wfs.detector_pupil_px,
            wfs.oversampling,
            wfs.pupil_separation_px,
            focal_sampling=wfs.focal_sampling,
        )
        pupil = circular_pupil(
            geometry.n_phase, config.telescope.central_obstruction, edge=wfs.pupil_edge
        )
        backend = FFTBackend(precision=num.precision, threads=num.threads, planner=num.fft_planner)
        points = wfs.modulation_points
        if points is not None and len(points) == 1:
            points = points * len(wfs.wavelengths_nm)
        if points is None and wfs.modulation_spacing_lambda_over_d != 1.0:
            points = tuple(
                default_modulation_points(
                    modulation_radius_lambda_over_d(
                        wfs.modulation_arcsec, w, config.telescope.diameter_m
                    ),
                    wfs.modulation_spacing_lambda_over_d,
                )
                for w in wfs.wavelengths_nm
            )
        pyramid = PolychromaticPyramid(
            wfs.wavelengths_nm,
            config.telescope.diameter_m,
            wfs.modulation_arcsec,
            geometry,
            pupil=pupil,
            n_modulation_points=points,
            backend=backend,
            method=wfs.method,
            kernels=num.kernels,
            chunk_bytes=int(num.chunk_mib * 2**20),
            pupil_offset_px=band_pupil_offsets(config),
        )
    except ParameterError as exc:
        raise ConfigError(config_key(exc.parameter), exc.reason) from None
    return pupil, pyramid


def _wfs_key(config: SimulationConfig) -> dict:
    """WFS items of a cache key; numerics options at their default are left out so
    existing cache entries stay valid."""
    wfs = asdict(config.wfs)
    if wfs.get("focal_sampling") is None:
        wfs.pop("focal_sampling", None)
    if wfs.get("pupil_edge") == "binary":
        wfs.pop("pupil_edge", None)
    return wfs


def calibration_key(config: SimulationConfig, photons: np.ndarray) -> str:
    """Hash of what an interaction matrix depends on."""
    return _hash(calibration_inputs(config, photons))


def calibration_inputs(config: SimulationConfig, photons: np.ndarray) -> dict:
    """What an interaction matrix depends on (hashed into its cache key)."""
    det = config.detector
    linear = det.dead_time_us == 0 and det.dark_count_rate_hz == 0 and det.hot_pixel_fraction == 0
    # With a linear detector the slopes do not depend on the absolute flux, only on
    # the flux ratio between bands (which the summed scheme weighs).
    total = photons.sum()
    flux = (photons / total if total > 0 else np.ones_like(photons)) if linear else photons
    disp = config.dispersion
    # Only a configuration that uses the section records it, so older cache entries stay valid.
    chromatic = {"dispersion": asdict(disp)} if disp.enabled or disp.measured_bands else {}
    return json.loads(
        json.dumps(
            chromatic
            | {
                "version": __version__,
                "telescope": asdict(config.telescope),
                "wfs": _wfs_key(config),
                "detector": asdict(det) | {"photon_noise": None},
                "flux": np.round(flux, 10).tolist(),
                "dm": asdict(config.dm),
                # weighted and mmse reuse the combined matrix: same frames, other weights
                "reduction": (
                    ["single", config.control.band]
                    if config.control.scheme == "single"
                    else ["summed"]
                    if config.control.scheme == "summed"
                    else ["all"]
                ),
                "pushpull_nm": config.control.pushpull_nm,
                "precision": config.numerics.precision,
            },
            default=str,
        )
    )


def build_control_matrix(
    config: SimulationConfig,
    sensor: PyramidSensor,
    dm: ModalDM,
    interaction: np.ndarray,
    kl_variance_nm2: np.ndarray | None,
) -> ControlMatrix:
    """Control matrix of the configured scheme."""
    ctl = config.control
    scheme = sensor.scheme
    try:
        if scheme.name == "mmse":
            if kl_variance_nm2 is None:
                raise ConfigError("control.scheme", "mmse needs the KL variances")
            return mmse_control_matrix(interaction, sensor.slope_noise_variance(), kl_variance_nm2)
        weights = 1.0 / np.sqrt(sensor.slope_noise_variance()) if scheme.noise_weighted else None
        return svd_control_matrix(interaction, ctl.svd_truncate_count, ctl.svd_rcond, weights)
    except ParameterError as exc:
        raise ConfigError(f"control.{exc.parameter}", exc.reason) from None


def kl_prior_variance_nm2(config: SimulationConfig, dm: ModalDM) -> np.ndarray:
    """Open-loop variance of each KL mode (nm^2) from a short set of random screens."""
    from aotools.turbulence.phasescreen import ft_phase_screen

    n = dm.pupil.shape[0]
    rng = np.random.default_rng(12345)
    dx = config.telescope.diameter_m / n
    samples = []
    for _ in range(40):
        screen = ft_phase_screen(
            config.atmosphere.r0_500nm_m, 2 * n, dx, config.atmosphere.L0_m, 0.01, seed=rng
        )[:n, :n]
        samples.append(dm.project(screen * 500.0 / (2 * np.pi)))
    return np.var(np.array(samples), axis=0) + 1e-6


def build(
    config: SimulationConfig,
    progress: ProgressCallback | None = None,
    cache_dir: Path | None = None,
) -> Components:
    """Build every component, calibrating (or loading) the interaction matrix.

    Parameters
    ----------
    config : SimulationConfig
    progress : callable, optional
        ``progress(done, total)`` during calibration.
    cache_dir : pathlib.Path, optional
        Cache location; default :func:`default_cache_dir`.
    """
    import time

    timings: dict[str, float] = {}
    cache = DiskCache(cache_dir, config.numerics.cache)
    t0 = time.perf_counter()
    pupil, pyramid = build_optics(config)
    photons = photons_for(config)
    detector = build_detector(config, (pyramid.geometry.detector_size_px,) * 2)
    n_bands = len(config.wfs.wavelengths_nm)
    try:
        scheme = make_scheme(config.control.scheme, config.control.band, n_bands)
    except ParameterError as exc:
        raise ConfigError(f"control.{exc.parameter}", exc.reason) from None
    sensor = PyramidSensor(
        pyramid,
        detector,
        photons,
        scheme,
        config.wfs.normalisation,
        config.wfs.valid_threshold,
        config.detector.photon_noise,
        band_groups=band_groups(config),
    )
    timings["optics_s"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    kl_inputs = {
        "v": __version__,
        "n": config.dm.n_modes,
        "px": pyramid.geometry.n_phase,
        "obs": config.telescope.central_obstruction,
        **({"edge": config.wfs.pupil_edge} if config.wfs.pupil_edge != "binary" else {}),
    }
    kl_key = _hash(kl_inputs)
    n_phase = pyramid.geometry.n_phase
    cached = cache.load("kl", kl_key, shapes={"modes": (config.dm.n_modes, n_phase, n_phase)})
    if cached is None:
        modes = make_kl_modes(config.dm.n_modes, pupil, config.telescope.central_obstruction)
        cache.save("kl", kl_key, inputs=kl_inputs, modes=modes.astype(np.float32))
    else:
        modes = cached["modes"].astype(float)
    dm = ModalDM(modes, pupil)
    timings["kl_basis_s"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    im_inputs = calibration_inputs(config, photons)
    im_key = _hash(im_inputs)
    cached = cache.load(
        "interaction", im_key, shapes={"interaction": (sensor.n_slopes, dm.n_modes)}
    )
    if cached is None:
        interaction = sensor.interaction_matrix(
            dm.opd_nm, dm.n_modes, config.control.pushpull_nm, progress=progress
        )
        cache.save(
            "interaction",
            im_key,
            inputs=im_inputs,
            interaction=interaction,
        )
    else:
        interaction = cached["interaction"]
    timings["interaction_matrix_s"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    prior = kl_prior_variance_nm2(config, dm) if scheme.name == "mmse" else None
    control = build_control_matrix(config, sensor, dm, interaction, prior)
    timings["control_matrix_s"] = time.perf_counter() - t0

    atm_cfg = config.atmosphere
    atmosphere = Atmosphere(
        pyramid.geometry.n_phase,
        config.telescope.diameter_m / pyramid.geometry.n_phase,
        atm_cfg.r0_500nm_m,
        atm_cfg.L0_m,
        [Layer(lay.fraction, lay.wind_speed_m_s, lay.wind_direction_deg) for lay in atm_cfg.layers],
        1.0 / config.loop.frame_rate_hz,
        np.random.default_rng([config.seed, 1]),
        interpolation_order=atm_cfg.interpolation_order,
    )
    science = ScienceCamera(
        pupil,
        config.science.wavelength_nm,
        config.science.padding,
        config.loop.burn_in_frames,
        # single-threaded like the WFS workers, so no FFTW thread spins between them
        backend=FFTBackend(
            config.numerics.precision, threads=1, planner=config.numerics.fft_planner
        ),
    )
    return Components(
        config,
        pupil,
        pyramid,
        detector,
        sensor,
        dm,
        atmosphere,
        science,
        interaction,
        control,
        photons,
        timings,
    )
