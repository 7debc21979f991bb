"""Turn a plan into components (the one builder of docs/design.md, section 1).

Expensive set-up products (KL basis, interaction matrices) are cached on disk under
:func:`~soapy_pwfs.runtime.cache.default_cache_dir` (``$SOAPY_PWFS_CACHE`` or
``~/.cache/soapy_pwfs``), keyed by a hash of exactly the configuration items they
depend on. Delete the folder (or run ``soapy_pwfs cache --clear``) to clear it.
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from soapy_pwfs._version import __version__
from soapy_pwfs.assembly.plan import Plan, resolve
from soapy_pwfs.config.keys import config_key
from soapy_pwfs.config.schema import SimulationConfig
from soapy_pwfs.control.reconstructor import ControlMatrix
from soapy_pwfs.errors import ConfigError, ParameterError
from soapy_pwfs.families.protocols import Detector, SensorOptics, modulation_points
from soapy_pwfs.families.sensor import PolychromaticSensor, ProgressCallback
from soapy_pwfs.optics.fft import FFTBackend
from soapy_pwfs.optics.geometry import circular_pupil
from soapy_pwfs.physics.atmosphere import Atmosphere, Layer
from soapy_pwfs.physics.dm import Mirror, ModalDM, make_kl_modes
from soapy_pwfs.physics.science import ScienceCamera
from soapy_pwfs.runtime.cache import DiskCache, WisdomFile, array_checksum, hash_inputs

log = logging.getLogger(__name__)


def _hash(payload: Any) -> str:
    return hash_inputs(payload)


@dataclass
class Components:
    """Everything a simulation is made of."""

    plan: Plan
    pupil: np.ndarray
    optics: SensorOptics
    detector: Detector
    sensor: PolychromaticSensor
    dm: Mirror
    atmosphere: Atmosphere
    science: ScienceCamera
    interaction: np.ndarray
    control: ControlMatrix
    timings_s: dict[str, float]

    @property
    def config(self) -> SimulationConfig:
        """The configuration of the plan."""
        return self.plan.config

    @property
    def photons_per_band(self) -> np.ndarray:
        """Mean photons per frame entering the WFS in each band."""
        return self.plan.photons_per_band


def build_detector(plan: Plan, shape: tuple[int, int] | None = None) -> Detector:
    """The detector that ``detector.type`` names, for a ``(ny, nx)`` frame (default: the
    sensor's frame)."""
    shape = plan.wfs.frame_shape if shape is None else shape
    try:
        if plan.channels is None:
            return plan.detector.build(shape)
        return plan.detector.build(shape, channels=plan.channels)
    except ParameterError as exc:
        raise ConfigError(config_key(exc.parameter, "detector"), exc.reason) from None
    except ValueError as exc:
        # from_config checks what the detector refuses; this only catches a member
        # that checks less, still naming the key its message starts with
        name = str(exc).split(" ", 1)[0]
        key = name if name in {f.name for f in fields(plan.config.detector)} else "type"
        raise ConfigError(f"detector.{key}", str(exc)) from None


def fft_backend(config: SimulationConfig, threads: int | None = None) -> FFTBackend:
    """The FFT backend of ``numerics`` (``threads``: default ``numerics.threads``)."""
    num = config.numerics
    return FFTBackend(
        num.precision,
        num.threads if threads is None else threads,
        num.fft_planner,
        wisdom=WisdomFile.default(num.precision),
    )


def build_optics(
    plan: Plan, pupil: np.ndarray | None = None, backend: FFTBackend | None = None
) -> tuple[np.ndarray, SensorOptics]:
    """Pupil and the sensor's optics (``pupil``/``backend``: defaults of the plan)."""
    config = plan.config
    if pupil is None:
        pupil = plan.wfs.default_pupil(config.telescope.central_obstruction)
    optics = plan.wfs.build_optics(
        pupil,
        fft_backend(config) if backend is None else backend,
        config.numerics.kernels,
        int(config.numerics.chunk_mib * 2**20),
        plan.sampling,
    )
    return pupil, optics


def build_sensor(
    plan: Plan,
    optics: SensorOptics,
    detector: Detector,
    photon_noise: bool | None = None,
) -> PolychromaticSensor:
    """The sensor: optics, signals, detector, flux and the configured band reduction."""
    config = plan.config
    return PolychromaticSensor(
        optics,
        plan.wfs.build_signals(optics, detector.alive_mask),
        detector,
        plan.photons_per_band,
        plan.scheme.reduction,
        config.detector.photon_noise if photon_noise is None else photon_noise,
        band_groups=plan.band_groups,
        sampling=plan.sampling,
    )


def calibration_key(plan: Plan) -> str:
    """Hash of what an interaction matrix depends on."""
    return _hash(calibration_inputs(plan))


def dm_key(config: SimulationConfig) -> dict:
    """What the mirror's modes depend on; the KL mirror's key is the one it always had."""
    dm = config.dm
    if dm.basis == "kl":
        return {"n_modes": dm.n_modes}
    return {**asdict(dm), "L0_m": config.atmosphere.L0_m}


def calibration_inputs(plan: Plan) -> dict:
    """What an interaction matrix depends on (hashed into its cache key)."""
    config, detector, photons = plan.config, plan.detector, plan.photons_per_band
    # With a linear detector the slopes do not depend on the absolute flux, only on
    # the flux ratio between bands (which the summed reduction weighs).
    total = photons.sum()
    flux = (photons / total if total > 0 else np.ones_like(photons)) if detector.linear else photons
    disp = config.dispersion
    # Only a configuration that uses the section records it, so older cache entries stay valid.
    chromatic = {"dispersion": asdict(disp)} if disp.enabled or disp.measured_bands else {}
    if plan.sampling is not None:  # the samples' photons follow the source spectrum
        phot = config.photometry
        chromatic["spectrum"] = [phot.model, phot.temperature_k, phot.spectrum_csv]
        chromatic["sample_weights"] = np.round(plan.sampling.weights, 12).tolist()
        chromatic["channel_points"] = list(modulation_points(plan.wfs))
    return json.loads(
        json.dumps(
            chromatic
            | {
                "version": __version__,
                "telescope": asdict(config.telescope),
                "wfs": plan.wfs.cache_key(),
                "detector": detector.cache_key(),
                "flux": np.round(flux, 10).tolist(),
                "dm": dm_key(config),
                # the reconstructor is left out: every one inverts the same matrix
                "reduction": plan.scheme.reduction.cache_key(),
                "pushpull_nm": config.control.pushpull_nm,
                "precision": config.numerics.precision,
                # estimate plans are the same in every process: an estimate run never
                # reuses a matrix measured under another process's timed plans
                **(
                    {"fft_planner": config.numerics.fft_planner}
                    if config.numerics.fft_planner != "measure"
                    else {}
                ),
            },
            default=str,
        )
    )


def build_control_matrix(
    plan: Plan,
    sensor: PolychromaticSensor,
    dm: Mirror,
    interaction: np.ndarray,
) -> ControlMatrix:
    """Control matrix of the configured reconstructor.

    The reconstructor asks for the slope noise and the KL prior only if it uses them.
    """
    config = plan.config
    try:
        return plan.scheme.reconstructor.control_matrix(
            interaction,
            sensor.slope_noise_variance,
            lambda: kl_prior_variance_nm2(config, dm),
        )
    except ParameterError as exc:
        raise ConfigError(f"control.{exc.parameter}", exc.reason) from None


def kl_prior_variance_nm2(config: SimulationConfig, dm: Mirror) -> np.ndarray:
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


def build_dm(config: SimulationConfig, pupil: np.ndarray, cache: DiskCache) -> Mirror:
    """The DM of ``dm.basis``: KL modes on the pupil, or actuators (cached on disk)."""
    if config.dm.basis == "actuator_kl":
        return build_actuator_dm(config, pupil, cache)
    n_phase = pupil.shape[0]
    obstruction = config.telescope.central_obstruction
    # The basis is orthonormal on its pupil: a pupil other than the binary annulus
    # (a grey edge, a sensor's own) enters the key by its bytes.
    standard = np.array_equal(pupil, circular_pupil(n_phase, obstruction))
    kl_inputs = {
        "v": __version__,
        "n": config.dm.n_modes,
        "px": n_phase,
        "obs": obstruction,
        **({} if standard else {"pupil": array_checksum({"pupil": pupil})}),
    }
    kl_key = _hash(kl_inputs)
    cached = cache.load("kl", kl_key, shapes={"modes": (config.dm.n_modes, n_phase, n_phase)})
    if cached is None:
        modes = make_kl_modes(config.dm.n_modes, pupil, config.telescope.central_obstruction)
        # stored as float32, and used as stored whether it was just made or read back:
        # a run's result must not depend on the cache state (or numerics.cache)
        modes = modes.astype(np.float32)
        cache.save("kl", kl_key, inputs=kl_inputs, modes=modes)
    else:
        modes = cached["modes"]
    return ModalDM(modes.astype(float), pupil)


def build_actuator_dm(config: SimulationConfig, pupil: np.ndarray, cache: DiskCache) -> Mirror:
    """Actuator mirror with the KL basis of its own space (the basis cached on disk)."""
    from soapy_pwfs.physics.dm_actuators import (
        ActuatorDM,
        actuator_kl_basis,
        actuator_positions,
        default_actuators_across,
        influence_matrix,
    )

    d = config.dm
    across = d.actuators_across or default_actuators_across(d.n_modes)
    diameter = config.telescope.diameter_m
    obstruction = config.telescope.central_obstruction
    try:
        positions, pitch = actuator_positions(across, diameter, obstruction)
        influence = influence_matrix(pupil, diameter, positions, pitch, d.coupling)
    except ParameterError as exc:
        raise ConfigError(f"dm.{exc.parameter}", exc.reason) from None
    inputs = {
        "v": __version__,
        "n": d.n_modes,
        "px": pupil.shape[0],
        "obs": obstruction,
        "across": across,
        "coupling": d.coupling,
        "D": diameter,
        "L0": config.atmosphere.L0_m,
        "pupil": array_checksum({"pupil": pupil}),
    }
    key = _hash(inputs)
    cached = cache.load("actuator_kl", key, shapes={"basis": (len(positions), d.n_modes)})
    if cached is None:
        try:
            basis, _ = actuator_kl_basis(influence, positions, config.atmosphere.L0_m, d.n_modes)
        except ParameterError as exc:
            raise ConfigError(f"dm.{exc.parameter}", exc.reason) from None
        # used as stored, made or read back: a result must not depend on the cache state
        basis = basis.astype(np.float32)
        cache.save("actuator_kl", key, inputs=inputs, basis=basis)
    else:
        basis = cached["basis"]
    return ActuatorDM(influence, basis, pupil)


def calibrate(
    plan: Plan,
    sensor: PolychromaticSensor,
    dm: Mirror,
    cache: DiskCache,
    progress: ProgressCallback | None = None,
) -> np.ndarray:
    """Push-pull interaction matrix (cached on disk, keyed by :func:`calibration_inputs`)."""
    config = plan.config
    im_inputs = calibration_inputs(plan)
    im_key = _hash(im_inputs)
    cached = cache.load(
        "interaction", im_key, shapes={"interaction": (sensor.n_slopes, dm.n_modes)}
    )
    if cached is not None:
        return cached["interaction"]
    parts = []
    for lo, hi in calibration_chunks(dm.n_modes):
        parts.append(
            calibration_part(
                sensor, dm, cache, im_inputs, lo, hi, config.control.pushpull_nm, progress
            )
        )
    interaction = np.concatenate(parts, axis=1)
    cache.save("interaction", im_key, inputs=im_inputs, interaction=interaction)
    for lo, hi in calibration_chunks(dm.n_modes):  # the whole matrix holds them now
        cache.remove("interaction_part", _hash(calibration_part_inputs(im_inputs, lo, hi)))
    return interaction


#: Modes per calibration chunk: a multiple of the sensor's batch (16), so chunking
#: changes no column; each chunk is cached as it is done (an interrupted calibration
#: resumes from its last chunk) and is a task a scheduler can run elsewhere.
CALIBRATION_CHUNK_MODES = 64


def calibration_chunks(n_modes: int, size: int = CALIBRATION_CHUNK_MODES) -> list[tuple[int, int]]:
    """``(first, stop)`` mode ranges of the calibration chunks."""
    return [(lo, min(lo + size, n_modes)) for lo in range(0, n_modes, size)]


def calibration_part_inputs(im_inputs: dict, lo: int, hi: int) -> dict:
    """What the columns ``lo:hi`` of a calibration depend on (their cache key's inputs)."""
    return {**im_inputs, "modes": [lo, hi]}


def calibration_part(
    sensor: PolychromaticSensor,
    dm: Mirror,
    cache: DiskCache,
    im_inputs: dict,
    lo: int,
    hi: int,
    amplitude_nm: float,
    progress: ProgressCallback | None = None,
) -> np.ndarray:
    """Columns ``lo:hi`` of the interaction matrix, from the cache or measured and cached."""
    inputs = calibration_part_inputs(im_inputs, lo, hi)
    key = _hash(inputs)
    cached = cache.load("interaction_part", key, shapes={"columns": (sensor.n_slopes, hi - lo)})
    if cached is not None:
        if progress is not None:
            progress(hi, dm.n_modes)
        return cached["columns"]
    columns = sensor.interaction_matrix(
        dm.opd_nm, dm.n_modes, amplitude_nm, progress=progress, modes=(lo, hi)
    )
    cache.save("interaction_part", key, inputs=inputs, columns=columns)
    return columns


def build_atmosphere(
    config: SimulationConfig, n_phase: int, step_s: float | None = None
) -> Atmosphere:
    """Frozen-flow layers on the phase grid, drawn from ``[seed, 1]``.

    ``step_s`` is the time between reads [s]; default one loop frame. The screens depend
    only on the seed and the wind, so any step samples the same turbulence.
    """
    atm = config.atmosphere
    return Atmosphere(
        n_phase,
        config.telescope.diameter_m / n_phase,
        atm.r0_500nm_m,
        atm.L0_m,
        [Layer(lay.fraction, lay.wind_speed_m_s, lay.wind_direction_deg) for lay in atm.layers],
        1.0 / config.loop.frame_rate_hz if step_s is None else step_s,
        np.random.default_rng([config.seed, 1]),
        interpolation_order=atm.interpolation_order,
    )


def build_science(config: SimulationConfig, pupil: np.ndarray) -> ScienceCamera:
    """Science camera at ``science.wavelength_nm``."""
    return ScienceCamera(
        pupil,
        config.science.wavelength_nm,
        config.science.padding,
        config.loop.burn_in_frames,
        # single-threaded like the WFS workers, so no FFTW thread spins between them
        backend=fft_backend(config, threads=1),
    )


def build(
    plan: Plan | SimulationConfig,
    progress: ProgressCallback | None = None,
    cache_dir: Path | None = None,
) -> Components:
    """Build every component of a plan, calibrating (or loading) the interaction matrix.

    Parameters
    ----------
    plan : Plan or SimulationConfig
        From :func:`soapy_pwfs.assembly.resolve` (a configuration is resolved here).
    progress : callable, optional
        ``progress(done, total)`` during calibration.
    cache_dir : pathlib.Path, optional
        Cache location; default :func:`default_cache_dir`.
    """
    if not isinstance(plan, Plan):
        plan = resolve(plan)
    config = plan.config
    timings: dict[str, float] = {}
    cache = DiskCache(cache_dir, config.numerics.cache)
    t0 = time.perf_counter()
    pupil, optics = build_optics(plan)
    detector = build_detector(plan)
    sensor = build_sensor(plan, optics, detector)
    timings["optics_s"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    dm = build_dm(config, pupil, cache)
    timings["kl_basis_s"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    interaction = calibrate(plan, sensor, dm, cache, progress)
    timings["interaction_matrix_s"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    control = build_control_matrix(plan, sensor, dm, interaction)
    timings["control_matrix_s"] = time.perf_counter() - t0

    return Components(
        plan,
        pupil,
        optics,
        detector,
        sensor,
        dm,
        build_atmosphere(config, plan.wfs.n_phase, plan.turbulence_step_s),
        build_science(config, pupil),
        interaction,
        control,
        timings,
    )
