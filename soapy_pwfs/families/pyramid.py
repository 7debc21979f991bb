"""The ``pyramid`` wavefront-sensor type: the modulated pyramid of the paper.

Its settings are the ``wfs`` keys beyond the bands (sampling, modulation, slopes); from
them :meth:`PyramidMember.from_config` derives once the sampling (a
:class:`~soapy_pwfs.optics.geometry.PyramidGeometry`), each band's modulation (radius in
lambda/D, points, field limit) and the prism's chromatic pupil offsets. The plan keeps
the member; the build asks it for the optics (one
:class:`~soapy_pwfs.optics.polychromatic.PolychromaticPyramid` for all bands, one shared
propagator) and the slopes (:class:`~soapy_pwfs.optics.slopes.SlopeComputer`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, ClassVar

import numpy as np

from soapy_pwfs.config.checks import band_widths_nm
from soapy_pwfs.config.keys import config_key
from soapy_pwfs.config.registry import WAVEFRONT_SENSORS
from soapy_pwfs.config.schema import SimulationConfig, WFSConfig, spec
from soapy_pwfs.errors import ConfigError, ParameterError
from soapy_pwfs.families.band_reductions import SeparateBands, SingleBand
from soapy_pwfs.families.prism import band_pupil_offsets
from soapy_pwfs.families.protocols import BandReduction, Detector
from soapy_pwfs.families.sensor import PolychromaticSensor
from soapy_pwfs.optics.bands import BandModulation, band_modulations
from soapy_pwfs.optics.fft import FFTBackend
from soapy_pwfs.optics.geometry import (
    ARCSEC_RAD,
    PyramidGeometry,
    circular_pupil,
    lambda_over_d_rad,
    make_geometry,
)
from soapy_pwfs.optics.polychromatic import PolychromaticPyramid
from soapy_pwfs.optics.slopes import SlopeComputer, valid_pixel_map
from soapy_pwfs.optics.spectral import SpectralSampling
from soapy_pwfs.optics.submodulation import SubModulatedPyramid


@dataclass(frozen=True)
class PyramidWFSConfig(WFSConfig):
    """``wfs`` keys of ``type: pyramid``."""

    type: str = spec(
        "pyramid",
        "Wavefront sensor type: pyramid (the modulated pyramid of the paper).",
        "",
        registry="wfs",
        since=2,
    )
    modulation_arcsec: float = spec(
        0.08,
        "Radius of the circular modulation on sky, shared by all bands.",
        "arcsec",
        ge=0,
        soapy="amplitude_modulation",
    )
    modulation_points: tuple[int, ...] | None = spec(
        None,
        "Modulation points, one for all bands or one per band; null: spacing <= "
        "modulation_spacing_lambda_over_d on the circle.",
        "",
        ge=1,
        per_band=True,
        soapy="nb_modulation",
        soapy_use="when_set",
    )
    modulation_spacing_lambda_over_d: float = spec(
        1.0,
        "Largest spacing of modulation points along the circle when modulation_points "
        "is null (1: the peers' rule; see docs/convergence.md).",
        "lambda/D",
        gt=0,
    )
    detector_pupil_px: int = spec(
        40,
        "Detector pixels across each pupil image.",
        "px",
        ge=2,
        soapy="nxSubaps",
        soapy_use="derived",
    )
    pupil_separation_px: int = spec(
        4,
        "Gap between pupil images on the detector.",
        "px",
        ge=0,
        soapy="pupil_separation",
        soapy_use="when_set",
    )
    oversampling: int = spec(
        2,
        "Phase pixels per detector pixel (phase grid = detector_pupil_px * oversampling).",
        "",
        ge=1,
        soapy="nxSubaps",
        soapy_use="derived",
    )
    normalisation: str = spec(
        "global",
        "Slope normalisation: global (mean 4-pupil flux), local (per pixel) or "
        "all_channels (each energy bin by the flux of all bins times its share).",
        "",
        choices=("global", "local", "all_channels"),
    )
    valid_threshold: float = spec(
        0.5, "Minimum illuminated fraction of a detector pixel to use it.", "", gt=0, le=1
    )
    dead_pixels: str = spec(
        "exclude_position",
        "A detector pixel that does not work (pixel_yield < 1): exclude_position drops the "
        "slopes of its position in all four pupils; keep_position keeps them, the dead "
        "pixel reading 0 (the calibrated slopes combine the three live pupils).",
        "",
        choices=("exclude_position", "keep_position"),
        since=3,
    )
    focal_sampling: float | None = spec(
        None,
        "Smallest focal-plane sampling at the pyramid tip (FFT padded beyond the "
        "geometric minimum, which is 2.2 for the paper; see docs/convergence.md). "
        "null: the geometric minimum.",
        "px per lambda/D",
        gt=0,
    )
    pupil_edge: str = spec(
        "binary",
        "Pupil edge on the phase grid: binary (pixel centres) or grey (area fraction of "
        "each edge pixel; see docs/convergence.md).",
        "",
        choices=("binary", "grey"),
    )
    method: str = spec(
        "separable",
        "Propagation: separable (fastest), shifted_mask (same result, one 2-D "
        "FFT per point) or direct (the paper's tilted pupil, reference).",
        "",
        choices=("separable", "shifted_mask", "direct"),
    )


@WAVEFRONT_SENSORS.register("pyramid", soapy="PolychromaticPyramid")
class PyramidMember:
    """Pyramid settings of a configuration, their derived sampling, and what they build.

    Parameters
    ----------
    settings : PyramidWFSConfig
    geometry : PyramidGeometry
        Detector, phase and FFT grids.
    modulations : tuple of BandModulation
        Per band: modulation radius (lambda/D), points, field limit.
    diameter_m : float
        Telescope diameter, m.
    pupil_offsets_px : numpy.ndarray or None
        Chromatic pupil offset of each channel (detector px, x and y), or None
        (achromatic).
    sampling : SpectralSampling or None
        Wavelength samples inside the bands (``wfs.spectral_samples``), unweighted (the
        plan gives them the source spectrum's photon shares); None: one per band.
    channel_modulations : tuple of BandModulation, optional
        Per channel (sample): radius, points, field limit; default the bands'.
    """

    Config: ClassVar[type] = PyramidWFSConfig
    sampling_key: ClassVar[str] = "wfs.oversampling"
    type_name: ClassVar[str]

    def __init__(
        self,
        settings: PyramidWFSConfig,
        geometry: PyramidGeometry,
        modulations: tuple[BandModulation, ...],
        diameter_m: float,
        pupil_offsets_px: np.ndarray | None = None,
        sampling: SpectralSampling | None = None,
        channel_modulations: tuple[BandModulation, ...] | None = None,
    ) -> None:
        self.settings = settings
        self.geometry = geometry
        self.modulations = tuple(modulations)
        self.diameter_m = float(diameter_m)
        self.pupil_offsets_px = pupil_offsets_px
        self.sampling = sampling
        self.channel_modulations = (
            self.modulations if channel_modulations is None else tuple(channel_modulations)
        )

    @classmethod
    def from_config(cls, config: SimulationConfig) -> PyramidMember:
        """Settings checked beyond the schema: sampling, modulation field, prism.

        Raises
        ------
        ConfigError
            On the key of the inconsistent sampling, a modulation circle beyond a band's
            focal field of view, or a prism the glass table cannot make.
        """
        wfs = config.wfs
        if not isinstance(wfs, PyramidWFSConfig):
            raise ConfigError("wfs.type", f"is {wfs.type!r}, not 'pyramid'")
        try:
            geometry = make_geometry(
                wfs.detector_pupil_px,
                wfs.oversampling,
                wfs.pupil_separation_px,
                focal_sampling=wfs.focal_sampling,
            )
            # the modulation circle of every band must fit its focal field
            modulations = band_modulations(
                wfs.wavelengths_nm,
                config.telescope.diameter_m,
                wfs.modulation_arcsec,
                geometry,
                wfs.modulation_points,
                wfs.modulation_spacing_lambda_over_d,
                require_fit=True,
            )
            sampling = _samples(wfs, band_widths_nm(config))
            channels = modulations
            if sampling is not None:  # and so must every wavelength sample's
                points = wfs.modulation_points
                channels = band_modulations(
                    sampling.wavelengths_nm,
                    config.telescope.diameter_m,
                    wfs.modulation_arcsec,
                    geometry,
                    None if points is None else [points[b] for b in sampling.band_of_sample],
                    wfs.modulation_spacing_lambda_over_d,
                    require_fit=True,
                )
        except ParameterError as exc:
            raise ConfigError(config_key(exc.parameter, "wfs"), exc.reason) from None
        offsets = band_pupil_offsets(config, None if sampling is None else sampling.wavelengths_nm)
        return cls(
            wfs,
            geometry,
            modulations,
            config.telescope.diameter_m,
            offsets,
            sampling,
            channels,
        )

    @property
    def n_phase(self) -> int:
        """Phase pixels across the pupil."""
        return self.geometry.n_phase

    @property
    def frame_shape(self) -> tuple[int, int]:
        """Detector frame (ny, nx): four pupil images and their gaps."""
        return (self.geometry.detector_size_px,) * 2

    def default_pupil(self, central_obstruction: float) -> np.ndarray:
        """Annular pupil on the phase grid with the configured edge model."""
        return circular_pupil(self.n_phase, central_obstruction, edge=self.settings.pupil_edge)

    def build_optics(
        self,
        pupil: np.ndarray,
        backend: FFTBackend,
        kernels: str = "numba",
        chunk_bytes: int | None = None,
        spectral_sampling: SpectralSampling | None = None,
    ) -> PolychromaticPyramid:
        """One polychromatic pyramid (all bands, and their wavelength samples, through
        one propagator); ``spectral_sampling``: the samples with their photon shares
        (default the member's own, flat per nm)."""
        s = self.settings
        extra = {} if chunk_bytes is None else {"chunk_bytes": chunk_bytes}
        try:
            return PolychromaticPyramid(
                s.wavelengths_nm,
                self.diameter_m,
                s.modulation_arcsec,
                self.geometry,
                pupil=pupil,
                # the user's counts (per band, for all its samples) or None: each
                # channel then takes the spacing rule at its own radius, as from_config
                # checked and describes (band-centre counts gave a band's blue sample
                # too few points)
                n_modulation_points=s.modulation_points,
                backend=backend,
                method=s.method,
                kernels=kernels,
                pupil_offset_px=self.pupil_offsets_px,
                modulation_spacing_lambda_over_d=s.modulation_spacing_lambda_over_d,
                spectral_sampling=self.sampling if spectral_sampling is None else spectral_sampling,
                modulations=self.modulations,  # computed once, in from_config
                channel_modulations=self.channel_modulations,
                **extra,
            )
        except ParameterError as exc:
            raise ConfigError(config_key(exc.parameter, "wfs"), exc.reason) from None

    def build_signals(self, optics: PolychromaticPyramid, alive_mask: np.ndarray) -> SlopeComputer:
        """Sx/Sy on the valid pixels (illuminated enough and alive in all four pupils)."""
        s = self.settings
        excluded = alive_mask if s.dead_pixels == "exclude_position" else None
        return slope_signals(optics, excluded, s.valid_threshold, s.normalisation)

    def substep_optics(
        self, optics: PolychromaticPyramid, n_substeps: int, kernels: str = "numba"
    ) -> SubModulatedPyramid:
        """The same optics cut into ``n_substeps`` groups of modulation points."""
        return SubModulatedPyramid(optics, n_substeps, kernels)

    def cache_key(self) -> dict[str, Any]:
        """The ``wfs`` keys (numerics options at their default left out, so that entries
        made before those options existed stay valid)."""
        wfs = asdict(self.settings)
        wfs.pop("type", None)  # the one type of the entries made before the family
        if self.sampling is None:
            wfs.pop("spectral_samples", None)  # the model of entries made before samples
        if wfs.get("focal_sampling") is None:
            wfs.pop("focal_sampling", None)
        if wfs.get("pupil_edge") == "binary":
            wfs.pop("pupil_edge", None)
        if wfs.get("dead_pixels") == "exclude_position":
            wfs.pop("dead_pixels", None)
        return wfs

    def describe(self) -> dict[str, Any]:
        """Sampling and per-band modulation, for ``soapy_pwfs info``."""
        g = self.geometry
        bands = [
            {
                "lambda_over_d_arcsec": lambda_over_d_rad(m.wavelength_nm, self.diameter_m)
                / ARCSEC_RAD,
                "modulation_lambda_over_d": m.modulation_lambda_over_d,
                "modulation_points": m.n_modulation_points,
            }
            for m in self.modulations
        ]
        sampling = {
            "phase_px_across_pupil": g.n_phase,
            "phase_pixel_m": self.diameter_m / g.n_phase,
            "detector_pupil_px": g.detector_pupil_px,
            "detector_frame_px": g.detector_size_px,
            "fft_size_px": g.fft_size,
            "focal_px_per_lambda_over_d": g.focal_px_per_lambda_over_d,
            "focal_field_lambda_over_d": g.field_of_view_lambda_over_d,
            "pupil_edge": self.settings.pupil_edge,
        }
        out = {"sampling": sampling, "bands": bands}
        if self.sampling is not None:
            out["spectral_samples"] = list(self.settings.spectral_samples)
            out["sample_wavelengths_nm"] = [m.wavelength_nm for m in self.channel_modulations]
            out["sample_modulation_points"] = [
                m.n_modulation_points for m in self.channel_modulations
            ]
        return out

    def modulation_points(self) -> tuple[int, ...]:
        """Points on the modulation circle of each channel (band, or wavelength sample)."""
        return tuple(m.n_modulation_points for m in self.channel_modulations)

    def sensed_wavelengths_nm(self) -> tuple[float, ...]:
        """The shortest wavelength each band senses: its centre, or the blue edge of its
        sub-intervals when it is sampled (its light reaches there)."""
        waves = list(self.settings.wavelengths_nm)
        if self.sampling is None:
            return tuple(waves)
        s = self.sampling
        return tuple(
            float(s.lower_nm[s.band_of_sample == b].min())
            if np.count_nonzero(s.band_of_sample == b) > 1
            else waves[b]
            for b in range(len(waves))
        )

    @staticmethod
    def soapy_sampling(pupil_size: int, n_subaps: int) -> dict[str, Any]:
        """The sampling keys for Soapy's phase grid of ``pupil_size`` pixels and
        ``n_subaps`` (Soapy's ``nxSubaps``) detector pixels across each pupil image."""
        if n_subaps < 2 or pupil_size % n_subaps:
            raise ConfigError(
                "wfs.detector_pupil_px",
                f"must divide Sim pupilSize ({pupil_size}) into whole phase pixels per "
                f"detector pixel (got {n_subaps}); {_soapy_suggestion(pupil_size, n_subaps)}",
            )
        return {"detector_pupil_px": n_subaps, "oversampling": pupil_size // n_subaps}

    def sampling_fix(self, needed_pixel_m: float) -> str:
        """The ``wfs.oversampling`` that gives phase pixels of at most ``needed_pixel_m``."""
        n_det = self.settings.detector_pupil_px
        needed = max(1, int(np.ceil(self.diameter_m / needed_pixel_m / n_det - 1e-9)))
        return f"Use wfs.oversampling >= {needed} for results of record."


def _soapy_suggestion(pupil_size: int, n_det: int) -> str:
    """The nxSubaps nearest the one asked for that divides pupilSize (at least 2 phase
    pixels per detector pixel), and the pupilSize that keeps the nxSubaps asked for."""
    divisors = [d for d in range(2, pupil_size // 2 + 1) if pupil_size % d == 0]
    parts = []
    if divisors:
        parts.append(f"nxSubaps: {min(divisors, key=lambda d: (abs(d - n_det), -d))}")
    if n_det >= 2:
        factor = max(2, round(pupil_size / n_det))
        parts.append(f"pupilSize: {factor * n_det} ({factor} phase px per detector px)")
    return "e.g. " + ", or ".join(parts) if parts else "use nxSubaps >= 2"


def _samples(wfs: PyramidWFSConfig, widths_nm: tuple[float, ...]) -> SpectralSampling | None:
    """The wavelength samples of ``wfs.spectral_samples`` (None: one per band)."""
    counts = tuple(wfs.spectral_samples)
    if max(counts) == 1:
        return None
    return SpectralSampling.from_bands(wfs.wavelengths_nm, widths_nm, counts)


def slope_signals(
    pyramid: PolychromaticPyramid,
    alive_mask: np.ndarray | None,
    valid_threshold: float = 0.5,
    normalisation: str = "global",
) -> SlopeComputer:
    """Sx/Sy on the valid pixels: illuminated by at least ``valid_threshold`` of a pixel
    and alive in all four pupil images (``alive_mask`` None: every illuminated position,
    a dead pixel reading 0)."""
    valid = valid_pixel_map(pyramid.pupil, pyramid.geometry, valid_threshold, alive_mask)
    return SlopeComputer(pyramid.geometry, valid, normalisation)


def pyramid_sensor(
    pyramid: PolychromaticPyramid,
    detector: Detector,
    photons_per_band,
    reduction: BandReduction | None = None,
    normalisation: str = "global",
    valid_threshold: float = 0.5,
    photon_noise: bool = True,
    band_groups: np.ndarray | None = None,
) -> PolychromaticSensor:
    """A pyramid sensor from plain parts, without a configuration (users, tests, examples).

    Parameters
    ----------
    pyramid : PolychromaticPyramid
        The optics.
    detector : Detector
        MKIDDetector, CCDDetector or any detector of the protocol.
    photons_per_band : array_like
        Mean photons per frame entering the pupil in each band.
    reduction : BandReduction or Scheme, optional
        How the bands reach the slopes (a scheme stands for its band reduction);
        default one band alone, or every band's slopes side by side.
    normalisation : {"global", "local"}
    valid_threshold : float
        Illuminated fraction of a valid detector pixel.
    photon_noise : bool
    band_groups : numpy.ndarray, optional
        Measured bin of each band (see :class:`PolychromaticSensor`).
    """
    if reduction is None:
        reduction = SingleBand(0) if pyramid.n_bands == 1 else SeparateBands()
    reduction = getattr(reduction, "reduction", reduction)  # a Scheme: its band reduction
    signals = slope_signals(pyramid, detector.alive_mask, valid_threshold, normalisation)
    return PolychromaticSensor(
        pyramid, signals, detector, photons_per_band, reduction, photon_noise, band_groups
    )
