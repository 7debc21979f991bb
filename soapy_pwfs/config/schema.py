"""The configuration schema: frozen dataclasses whose keys carry their unit.

Every field has metadata: ``doc`` (meaning), ``unit`` and optional bounds (``ge``,
``gt``, ``le``, ``lt``) or ``choices``; ``registry`` names the component family whose
registered members are the allowed values, ``per_band=True`` marks a list that may hold
one value for all bands (the loader repeats it, so code downstream sees one per band),
and a section with ``family`` metadata takes its dataclass from the member its
``type`` names. ``since`` (a schema revision, see :data:`SCHEMA_REVISION`) marks a key
added after the first campaign of record: at its default it is left out of a run's
fingerprint, so stored results stay valid when the schema grows (``fingerprint_dict``).
``docs/configuration.md`` is generated from these (``python -m soapy_pwfs.config.docs``)
and a test keeps it in sync.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from soapy_pwfs.config.fields import section, spec
from soapy_pwfs.config.schema_control import ControlConfig

#: Revision of the schema. Revision 1 is the schema of the first campaign of record
#: (results/paper/store), whose keys carry no ``since``; a key added later carries
#: ``since=<the revision that added it>`` (today's: this value).
SCHEMA_REVISION = 5


@dataclass(frozen=True)
class TelescopeConfig:
    """Telescope aperture."""

    diameter_m: float = spec(8.0, "Primary mirror diameter.", "m", gt=0)
    central_obstruction: float = spec(
        0.14, "Central obstruction diameter as a fraction of the diameter.", "", ge=0, lt=1
    )


@dataclass(frozen=True)
class LayerConfig:
    """One frozen-flow turbulent layer."""

    fraction: float = spec(
        1.0, "Fraction of the total Cn2 in this layer (fractions sum to 1).", "", gt=0, le=1
    )
    wind_speed_m_s: float = spec(10.0, "Wind speed.", "m/s", ge=0)
    wind_direction_deg: float = spec(0.0, "Direction the screen moves to (0 = +x, 90 = +y).", "deg")


@dataclass(frozen=True)
class AtmosphereConfig:
    """Von Karman turbulence."""

    r0_500nm_m: float = spec(0.12, "Fried parameter at 500 nm; scaled as lambda^(6/5).", "m", gt=0)
    L0_m: float = spec(25.0, "Outer scale.", "m", gt=0)
    layers: tuple[LayerConfig, ...] = spec((LayerConfig(),), "List of layers (fraction, wind).")
    interpolation_order: int = spec(
        3,
        "Sub-pixel frozen-flow interpolation: 1 bilinear (fast, smooths 1 px scales by "
        "~20 % and makes Strehl flicker), 3 cubic spline.",
        "",
        ge=1,
        le=3,
    )


@dataclass(frozen=True)
class WFSConfig:
    """Wavefront sensor: the keys every type shares (its bands); each type adds its own.

    The section is one flat mapping; ``type`` picks the member of the wavefront-sensor
    family (``soapy_pwfs.families``) whose settings dataclass, a subclass of this one,
    reads the other keys (``type: pyramid``: sampling and modulation).
    """

    type: str = spec(
        "pyramid",
        "Wavefront sensor type: pyramid (the modulated pyramid of the paper).",
        "",
        registry="wfs",
        since=2,
    )
    wavelengths_nm: tuple[float, ...] = spec(
        (1700.0,), "Centre of each sensing band, strictly increasing.", "nm", gt=0
    )
    bandwidths_nm: tuple[float, ...] | None = spec(
        None,
        "Width of each band, one for all bands or one per band: photometry, and the MKID "
        "band confusion (photons spread flat per nm across it); bands must not overlap. "
        "null: 10% of centre.",
        "nm",
        gt=0,
        per_band=True,
    )
    spectral_samples: tuple[int, ...] = spec(
        (1,),
        "Wavelength samples inside each band (one for all bands or one per band): each a "
        "monochromatic pyramid at the centre of one of K equal sub-intervals of the band "
        "(its own phase, modulation radius, points, dispersion offset), weighted by the "
        "source spectrum. 1: the band centre only (docs/broadband.md for how many a band "
        "needs).",
        "",
        ge=1,
        per_band=True,
        since=2,
    )


def _default_wfs() -> WFSConfig:
    # As for the detector: the types' settings live with their family members.
    from soapy_pwfs.config.registry import WAVEFRONT_SENSORS

    return WAVEFRONT_SENSORS.get("pyramid").Config()


@dataclass(frozen=True)
class DetectorConfig:
    """WFS detector: the keys every type shares; each type adds its own.

    The section is one flat mapping; ``type`` picks the member of the detector family
    (``soapy_pwfs.families``) whose settings dataclass, a subclass of this one, reads
    the other keys. A key that belongs to another type is refused unless it holds that
    type's default (which is what a resolved configuration of an older version wrote).
    """

    type: str = spec(
        "mkid",
        "Detector type: mkid (energy-resolving photon counter); ccd, emccd, eapd, cmos "
        "(integrating arrays: one summed band).",
        "",
        registry="detector",
    )
    photon_noise: bool = spec(
        True,
        "Draw Poisson photon noise (false: noiseless frames).",
        soapy="photonNoise",
        soapy_use="derived",  # the plug-in draws noise at read-out, as Soapy asks
    )
    quantum_efficiency: tuple[float, ...] = spec(
        (1.0,),
        "QE, one value for all bands or one per band (with quantum_efficiency_curve: a "
        "factor on the curve's band QE, e.g. a fill factor).",
        "",
        gt=0,
        le=1,
        per_band=True,
    )
    preset: str | None = spec(
        None,
        "A published detector (a shipped preset name, see docs/detectors.md, or a YAML "
        "path): its keys fill the keys this section leaves out.",
        "",
        since=3,
    )
    quantum_efficiency_curve: str | None = spec(
        None,
        "QE over wavelength (a shipped curve name or a CSV of wavelength_nm, "
        "quantum_efficiency): each band's QE is the curve weighted by the source "
        "spectrum inside the band; null: quantum_efficiency alone.",
        "",
        since=3,
    )
    format_px: tuple[int, ...] | None = spec(
        None,
        "Pixels the array has (ny, nx); the sensor's frame must fit. null: no limit.",
        "px",
        ge=1,
        since=3,
    )
    max_frame_rate_hz: float = spec(
        math.inf,
        "Fastest frame rate the array reads at the sensor's frame size (.inf: no limit).",
        "Hz",
        gt=0,
        since=3,
    )


def _default_detector() -> DetectorConfig:
    # The detector types' settings live with their family members, which import this
    # module: look the default type up when a configuration is made, not at import.
    from soapy_pwfs.config.registry import DETECTORS

    return DETECTORS.get("mkid").Config()


@dataclass(frozen=True)
class PhotometryConfig:
    """Guide star flux."""

    magnitude: float = spec(8.0, "Guide star magnitude.", "mag", ge=-30, le=35)
    model: str = spec(
        "equal",
        "equal: same flux in every band, flat per nm inside it (the paper); stellar: "
        "zero-colour star; blackbody: Planck spectrum at temperature_k; table: the "
        "spectrum of spectrum_csv, normalised in reference_band.",
        "",
        choices=("equal", "stellar", "blackbody", "table"),
    )
    reference_band: str = spec("V", "Standard band that sets the flux of the equal model.", "")
    temperature_k: float | None = spec(
        None, "Blackbody temperature (blackbody model only).", "K", gt=0
    )
    spectrum_csv: str | None = spec(
        None,
        "Source photon spectrum for model: table, a CSV of wavelength_nm, photon_flux "
        "(photons per unit wavelength, any scale; header row optional), relative to the "
        "working directory; interpolated linearly, it must cover the bands and "
        "reference_band.",
        since=2,
    )
    throughput: float = spec(1.0, "Telescope + WFS optics transmission.", "", gt=0, le=1)
    photons_per_frame: tuple[float, ...] | None = spec(
        None,
        "Override: photons per frame, one for all bands or one per band (for flux "
        "sweeps); null: from magnitude.",
        "photons",
        ge=0,
        per_band=True,
    )


@dataclass(frozen=True)
class DMConfig:
    """Modal deformable mirror."""

    n_modes: int = spec(500, "Controlled KL modes (piston excluded).", "", ge=1)
    basis: str = spec(
        "kl",
        "kl: continuous KL modes on the pupil (aotools; a dense modes x pixels array); "
        "actuator_kl: a mirror of Gaussian actuators driven through the KL basis of its "
        "own space (sparse influence functions: no modes x pixels array, for large "
        "telescopes).",
        "",
        choices=("kl", "actuator_kl"),
        since=2,
    )
    actuators_across: int = spec(
        0,
        "actuator_kl: actuators across the diameter (Fried geometry); 0: "
        "ceil(sqrt(2 n_modes)) + 1, about 1.6 n_modes actuators in the pupil.",
        "",
        ge=0,
        since=2,
    )
    coupling: float = spec(
        0.15,
        "actuator_kl: an influence function's value at the neighbouring actuator.",
        "",
        gt=0,
        lt=1,
        since=2,
    )


@dataclass(frozen=True)
class ScienceConfig:
    """Science camera."""

    wavelength_nm: float = spec(1650.0, "Imaging wavelength.", "nm", gt=0)
    padding: int = spec(4, "PSF samples per lambda/D.", "", ge=2)


@dataclass(frozen=True)
class LoopConfig:
    """Loop timing."""

    frame_rate_hz: float = spec(1000.0, "WFS frame rate.", "Hz", gt=0)
    frames: int = spec(1000, "Frames to simulate.", "frames", ge=1)
    burn_in_frames: int = spec(
        100, "Frames excluded from the long-exposure Strehl.", "frames", ge=0
    )
    strehl_precision: float = spec(
        0.0,
        "Stop once the long-exposure Strehl's standard error (batch means, corrected "
        "for the batches' correlation) is at or below this; loop.frames is then the "
        "most frames. 0: run loop.frames (docs/precision.md).",
        "",
        ge=0,
        lt=1,
        since=5,
    )
    precision_batch_frames: int | None = spec(
        None,
        "Frames per batch of that error; null: the turbulence's crossing time D / (the "
        "fastest layer's wind speed) in frames (shorter batches underestimate the error: "
        "docs/precision.md); at least 10 batches before a stop.",
        "frames",
        ge=1,
        since=5,
    )


@dataclass(frozen=True)
class FixedCountConfig:
    """fixed_count frame builder: the last N detected photons, a new frame every M."""

    photons_per_frame: int = spec(
        10000, "N: detected photons in every frame (all bands and pixels).", "photons", ge=1
    )
    update_every_photons: int = spec(
        100,
        "M: a new frame each time M more photons have arrived (at most one per "
        "sub-step: the DM clock; the rest are counted as superseded).",
        "photons",
        ge=1,
    )
    whole_cycles: bool = spec(
        False,
        "Close frames only at modulation-cycle boundaries: a frame is the fewest recent "
        "whole cycles holding >= N photons, made once M new photons have arrived (the "
        "count is then a minimum, and no part of the circle is counted twice).",
    )


@dataclass(frozen=True)
class SubModulationConfig:
    """sub_modulation frame builder: a sliding window of sub-steps, updated within a cycle."""

    window_substeps: int | None = spec(
        None,
        "Sub-steps per frame, a whole number of modulation cycles; null: one cycle "
        "(frame_builder.n_substeps).",
        "substeps",
        ge=1,
    )
    update_every_substeps: int = spec(1, "A new frame every this many sub-steps.", "substeps", ge=1)


@dataclass(frozen=True)
class FrameBuilderConfig:
    """How WFS frames are made: fixed exposure (default) or from the MKID photon stream.

    With ``type: fixed_exposure`` and ``stream: false`` the loop is the frame model
    (one frame per 1 / loop.frame_rate_hz). Every other choice runs the photon-stream
    loop: the modulation cycle (1 / loop.frame_rate_hz) is cut into ``n_substeps``,
    photons are drawn per sub-step and time-stamped, and ``loop.frames`` counts
    modulation cycles (the time base), whatever number of frames the builder makes.
    """

    type: str = spec(
        "fixed_exposure",
        "fixed_exposure (one frame per modulation cycle), fixed_count (last N photons) "
        "or sub_modulation (sliding window of sub-steps).",
        "",
        choices=("fixed_exposure", "fixed_count", "sub_modulation"),
    )
    stream: bool = spec(
        False,
        "fixed_exposure only: build its frames from the photon stream (true) instead "
        "of the frame model (false, the default loop). Other types always stream.",
    )
    n_substeps: int = spec(
        1,
        "Sub-steps per modulation cycle (equal groups of consecutive modulation "
        "points; must divide each band's points; = points for one point per sub-step).",
        "",
        ge=1,
    )
    sample_period_us: float = spec(
        1.0, "MKID read-out sample period; photon times are multiples of it.", "us", gt=0
    )
    turbulence_update: str = spec(
        "substep",
        "Advance the atmosphere every sub-step (sub-frame turbulence) or once per cycle.",
        "",
        choices=("substep", "cycle"),
    )
    latency_us: float = spec(
        0.0,
        "Time from the end of a frame to its DM command, rounded up to the next "
        "sub-step boundary (0: the next boundary, as the frame loop).",
        "us",
        ge=0,
    )
    chunk_photons: int = spec(
        262144, "Most photons drawn and held at once (bounds memory).", "photons", ge=1000
    )
    photon_table_path: str | None = spec(
        None,
        "Write every detected photon (true and measured wavelength) to this file, relative "
        "to the working directory: .npz, or .h5/.hdf5 in the MKIDPipeline photon-table "
        "layout (needs h5py; format: docs/photon_stream.md).",
    )
    fixed_count: FixedCountConfig = section(FixedCountConfig, "fixed_count settings.")
    sub_modulation: SubModulationConfig = section(SubModulationConfig, "sub_modulation settings.")


@dataclass(frozen=True)
class NumericsConfig:
    """Numerical settings."""

    precision: str = spec(
        "single", "FFT precision: single (complex64) or double.", "", choices=("single", "double")
    )
    threads: int | None = spec(None, "FFT worker threads; null: all cores.", "", ge=1)
    fft_planner: str = spec(
        "measure",
        "FFTW planning: measure (fastest; plans timed per process, so another "
        "process may round differently at 1e-7) or estimate (same plans everywhere: "
        "bit-identical results across processes).",
        "",
        choices=("measure", "estimate"),
    )
    chunk_mib: float = spec(
        1.0,
        "FFT buffer per batched inverse transform (1 MiB: 4 transforms at 176^2 "
        "stay in cache; 4 MiB was 20 % slower).",
        "MiB",
        gt=0,
    )
    profile: str = spec(
        "default",
        "Numerical profile: default (fast; its distance from converged is in "
        "docs/convergence.md) or accuracy (converged: fills wfs.focal_sampling and "
        "wfs.modulation_spacing_lambda_over_d where the file does not set them).",
        "",
        choices=("default", "accuracy"),
    )
    kernels: str = spec("numba", "Inner loops: numba or numpy.", "", choices=("numba", "numpy"))
    cache: bool = spec(True, "Cache KL basis and interaction matrices on disk.")


@dataclass(frozen=True)
class OutputConfig:
    """What a run writes."""

    save_modal_telemetry: bool = spec(
        True, "Save true and measured modal coefficients per frame (optical gains)."
    )
    figures: bool = spec(True, "Write PNG figures.")


@dataclass(frozen=True)
class DispersionConfig:
    """Chromatic pupil dispersion of the pyramid prism (docs/dispersion.md)."""

    enabled: bool = spec(
        False, "Displace each band's pupil images by the prism's dispersion (false: achromatic)."
    )
    glasses: tuple[str, ...] = spec(
        ("CaF2", "N-F2"),
        "Prism glass (single pyramid) or crown and flint (double pyramid, achromatised at "
        "design_wavelength_nm); names from soapy_pwfs.optics.dispersion.GLASSES.",
    )
    design_wavelength_nm: float = spec(
        1200.0,
        "Wavelength where the prism gives the nominal pupil layout (and no dispersion).",
        "nm",
        gt=0,
    )
    reference_wavelength_nm: float | None = spec(
        None,
        "Wavelength registered on the pixel grid (zero offset); null: the middle of the bands.",
        "nm",
        gt=0,
    )
    pupil_centre_px: float | None = spec(
        None,
        "Axis-to-pupil-centre distance along x of the prism design, detector px (offsets scale "
        "with it, e.g. 137.5 for a 250 px XAO layout); null: this sensor's own layout.",
        "px",
        gt=0,
    )
    measured_bands: int | None = spec(
        None,
        "Sum the detected bands into this many contiguous equal groups before the slopes (an "
        "MKID's energy bins wider than the simulated sub-bands); null: one per band.",
        "",
        ge=1,
    )


@dataclass(frozen=True)
class SimulationConfig:
    """A whole simulation."""

    name: str = spec(
        "run", "Label used in output folder names (runs/NAME_seedSEED).", filename=True
    )
    seed: int = spec(1, "Seed of every random draw (atmosphere, photon noise).", "", ge=0)
    telescope: TelescopeConfig = section(TelescopeConfig, "Telescope aperture.")
    atmosphere: AtmosphereConfig = section(AtmosphereConfig, "Turbulence.")
    wfs: WFSConfig = field(
        default_factory=_default_wfs,
        metadata={"doc": "Wavefront sensor.", "unit": "", "section": True, "family": "wfs"},
    )
    detector: DetectorConfig = field(
        default_factory=_default_detector,
        metadata={"doc": "WFS detector.", "unit": "", "section": True, "family": "detector"},
    )
    photometry: PhotometryConfig = section(PhotometryConfig, "Guide star.")
    dm: DMConfig = section(DMConfig, "Deformable mirror.")
    control: ControlConfig = section(ControlConfig, "Reconstructor and integrator.")
    science: ScienceConfig = section(ScienceConfig, "Science camera.")
    loop: LoopConfig = section(LoopConfig, "Loop timing.")
    frame_builder: FrameBuilderConfig = section(FrameBuilderConfig, "WFS frames and photon stream.")
    numerics: NumericsConfig = section(NumericsConfig, "Numerics.")
    output: OutputConfig = section(OutputConfig, "Outputs.")
    dispersion: DispersionConfig = section(DispersionConfig, "Chromatic pupil dispersion.")
