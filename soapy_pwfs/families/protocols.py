"""The seams between the simulation and its interchangeable components.

The assembly (:mod:`soapy_pwfs.assembly`) and the loop rely on these and nothing more,
so a new member of a family only has to satisfy its protocol (checked with
``isinstance`` in the tests).

Two sides per family: a *member* is the configuration side (its settings, their checks
naming the YAML key, what calibrations depend on) and builds the *component* the loop
runs (a detector, the optics and signals of a wavefront sensor, ...).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING, Any, ClassVar, Protocol, runtime_checkable

import numpy as np

from soapy_pwfs.control.reconstructor import ControlMatrix
from soapy_pwfs.optics.spectral import SpectralSampling

if TYPE_CHECKING:
    from soapy_pwfs.config.schema import SimulationConfig
    from soapy_pwfs.optics.fft import FFTBackend


# ----------------------------------------------------------------------------- detector


@runtime_checkable
class Detector(Protocol):
    """A WFS detector: mean photons per pixel per band in, counts per pixel out."""

    shape: tuple[int, int]
    n_output_bands: int
    alive_mask: np.ndarray

    def expected_counts(self, photons: np.ndarray) -> np.ndarray:
        """``(band, y, x)`` mean photons per frame -> ``(band', y, x)`` mean counts."""
        ...

    def detect(self, photons: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """One noisy frame of counts, ``(band', y, x)``."""
        ...

    def count_variance(self, counts: np.ndarray) -> np.ndarray:
        """Variance of each pixel's count about ``counts`` (its mean), same shape.

        The detector's noise model: Poisson for a photon counter, plus the read noise
        squared for an integrating array. Slope noise follows from it.
        """
        ...


@runtime_checkable
class DetectorMember(Protocol):
    """The configuration side of a detector type (``detector.type``)."""

    type_name: ClassVar[str]
    #: Its settings: a frozen dataclass subclassing ``config.schema.DetectorConfig``.
    Config: ClassVar[type]
    #: True when the frames keep the bands apart (an energy-resolving detector).
    separates_bands: ClassVar[bool]
    #: The checked settings (a ``Config`` instance; its ``quantum_efficiency`` holds one
    #: value per band, the QE curve's where the configuration names one).
    settings: Any

    @classmethod
    def from_config(cls, config: SimulationConfig) -> DetectorMember:
        """Checked settings (ConfigError naming the exact key) for this configuration."""
        ...

    def build(self, shape: tuple[int, int]) -> Detector:
        """The detector for a ``(ny, nx)`` frame."""
        ...

    def cache_key(self) -> dict[str, Any]:
        """What calibrations depend on (hashed into the interaction-matrix key)."""
        ...

    @property
    def linear(self) -> bool:
        """True when counts are proportional to flux (then calibration ignores flux)."""
        ...

    @property
    def has_background(self) -> bool:
        """True when the detector counts without light (dark counts, hot pixels)."""
        ...

    def resolving_power_per_band(self, wavelengths_nm: tuple[float, ...]) -> list | None:
        """Energy resolution R per band, or None for a detector without one."""
        ...

    def realism(self) -> dict[str, Any]:
        """What makes this detector less than ideal, for ``info`` and the results that
        state it (yield, dead time, count-rate limit; gain, excess noise, read noise,
        background), as plain numbers with their units in the names."""
        ...


# ----------------------------------------------------------------------------- wavefront sensor


@runtime_checkable
class SensorOptics(Protocol):
    """Noiseless optics of a wavefront sensor over its bands.

    Images are on the detector grid, one per band, each summing to at most 1 (the
    fraction of the band's photons that reaches the detector).
    """

    pupil: np.ndarray

    def intensity(self, opd_nm: np.ndarray) -> np.ndarray:
        """``(n, n)`` OPD [nm] on the phase grid -> ``(band, y, x)`` images."""
        ...

    def intensities(self, opd_nm: np.ndarray) -> np.ndarray:
        """``(N, n, n)`` OPDs [nm] -> ``(N, band, y, x)`` images."""
        ...


@runtime_checkable
class SignalModel(Protocol):
    """Detector frames -> the sensor's measurement vector (slopes, for a pyramid)."""

    #: Signals per channel (a band after the band reduction).
    n_slopes: int

    def set_reference(self, frames: np.ndarray) -> None:
        """Take ``(channel, y, x)`` noiseless frames of a flat wavefront as the zero."""
        ...

    def __call__(self, frames: np.ndarray) -> np.ndarray:
        """``(..., channel, y, x)`` frames -> ``(..., channel, n_slopes)`` signals."""
        ...

    def noise_variance(self, frames: np.ndarray, count_variance: np.ndarray) -> np.ndarray:
        """``(channel, n_slopes)`` signal variance for frames of mean ``frames`` whose
        pixels have variance ``count_variance`` (both ``(channel, y, x)``)."""
        ...


@runtime_checkable
class WavefrontSensorMember(Protocol):
    """The configuration side of a wavefront-sensor type (``wfs.type``).

    ``from_config`` computes once what the type derives from the configuration (its
    sampling, per-band numbers); the plan keeps the member, and everything downstream
    (validation, ``info``, the build, the photon stream, the Soapy plug-in) reads it.
    """

    type_name: ClassVar[str]
    #: Its settings: a frozen dataclass subclassing ``config.schema.WFSConfig``.
    Config: ClassVar[type]
    #: The key that sets its phase sampling (named by the sampling warning).
    sampling_key: ClassVar[str]
    #: Wavelength samples it places inside the bands (``wfs.spectral_samples``),
    #: unweighted, or None (each band at its centre). A type without samples refuses
    #: ``wfs.spectral_samples`` above 1 in ``from_config``.
    sampling: SpectralSampling | None

    @classmethod
    def from_config(cls, config: SimulationConfig) -> WavefrontSensorMember:
        """Checked settings and derived sampling (ConfigError naming the exact key)."""
        ...

    @property
    def n_phase(self) -> int:
        """Phase pixels across the pupil (the grid of the atmosphere, DM and science)."""
        ...

    @property
    def frame_shape(self) -> tuple[int, int]:
        """Detector frame ``(ny, nx)``."""
        ...

    def default_pupil(self, central_obstruction: float) -> np.ndarray:
        """The ``(n_phase, n_phase)`` pupil amplitude this sensor samples."""
        ...

    def build_optics(
        self,
        pupil: np.ndarray,
        backend: FFTBackend,
        kernels: str,
        chunk_bytes: int,
        spectral_sampling: SpectralSampling | None = None,
    ) -> SensorOptics:
        """Noiseless optics of every band (``spectral_sampling``: the samples with the
        source spectrum's photon shares)."""
        ...

    def build_signals(self, optics: SensorOptics, alive_mask: np.ndarray) -> SignalModel:
        """The signal model for these optics and the detector's working pixels."""
        ...

    def cache_key(self) -> dict[str, Any]:
        """What calibrations depend on (hashed into the interaction-matrix key)."""
        ...

    def describe(self) -> dict[str, Any]:
        """Sampling numbers for ``soapy_pwfs info`` (``sampling``) and per band
        (``bands``: one dict per band)."""
        ...

    def sampling_fix(self, needed_pixel_m: float) -> str:
        """How to reach a phase pixel of ``needed_pixel_m`` metres (for the warning)."""
        ...

    def sensed_wavelengths_nm(self) -> tuple[float, ...]:
        """The shortest wavelength of each band's light (its centre, or the blue edge
        of its samples): the phase-sampling rule applies there."""
        ...


# ----------------------------------------------------------------------------- capabilities
#
# What only some members can do. The package asks a member with ``isinstance`` against
# one of these (never its name, never ``hasattr``): the photon stream needs a
# ``ModulatedSensorMember`` and a ``PhotonCountingMember``, the dead-time statistics of a
# modulated frame a ``DeadTimeDetector`` behind ``PointResolvedOptics``.


@runtime_checkable
class SubstepOptics(Protocol):
    """A sensor's optics cut into sub-steps of its modulation cycle."""

    def intensity(self, opd_nm: np.ndarray, substep: int) -> np.ndarray:
        """``(n, n)`` OPD [nm] -> ``(band, y, x)`` images of sub-step ``substep``'s points,
        each band's summing to its share of the cycle's light."""
        ...


@runtime_checkable
class ModulatedSensorMember(Protocol):
    """A wavefront sensor with a modulation cycle (the photon stream cuts it in time)."""

    def modulation_points(self) -> tuple[int, ...]:
        """Points of each channel's modulation cycle (band, or wavelength sample)."""
        ...

    def substep_optics(self, optics: Any, n_substeps: int, kernels: str = "numba") -> SubstepOptics:
        """``optics`` (this member's) cut into ``n_substeps`` groups of modulation points."""
        ...


def modulation_points(wfs: Any) -> tuple[int, ...] | None:
    """Points of each channel's modulation cycle, or None for a sensor without one."""
    return wfs.modulation_points() if isinstance(wfs, ModulatedSensorMember) else None


@runtime_checkable
class PhotonEvents(Protocol):
    """Dated detected events of successive time slices (a photon counter's read-out)."""

    photons_arrived: int
    photons_lost_dead_time: int

    def slice_events(
        self, photons: np.ndarray, t_start_s: float, duration_s: float, rng: np.random.Generator
    ) -> Iterator[np.ndarray]:
        """Time-sorted chunks of ``detectors.photon_list.PHOTON_DTYPE`` events of one
        slice, given its ``(band, y, x)`` mean arriving photons."""
        ...


@runtime_checkable
class PhotonCounter(Protocol):
    """A detector that dates each photon: the photon stream reads it event by event."""

    shape: tuple[int, int]
    n_output_bands: int
    #: Non-paralyzable dead time [s] (0: none), recorded with a photon table.
    dead_time_s: float
    #: Centre [nm] of each output band, and the ``(n_output_bands + 1,)`` edges.
    band_wavelengths_nm: np.ndarray
    band_edges_nm: np.ndarray

    def photon_stream(self, sample_period_s: float, chunk_photons: int) -> PhotonEvents:
        """A read-out that reports times quantised to ``sample_period_s`` and draws at
        most ``chunk_photons`` photons at once."""
        ...


@runtime_checkable
class PhotonCountingMember(Protocol):
    """The configuration side of a :class:`PhotonCounter` (its ``build`` returns one)."""

    def check_photon_stream(self) -> None:
        """Raise :class:`~soapy_pwfs.errors.ConfigError` (naming the key) for settings
        the photon stream does not model; return when it can stream these."""
        ...


@runtime_checkable
class PointResolvedOptics(Protocol):
    """Optics that give each modulation point's image (not only the cycle's sum)."""

    n_modulation_points: np.ndarray
    #: Channel of each point, ``(n_points,)``, points of channel 0 first.
    band_of_point: np.ndarray

    def point_intensities(self, opd_nm: np.ndarray) -> np.ndarray:
        """``(N, n, n)`` OPDs [nm] -> ``(N, point, y, x)`` images, each summing to 1."""
        ...


@runtime_checkable
class DeadTimeDetector(Protocol):
    """A detector whose dead time makes a frame's counts depend on how the light moved
    through it: it counts the modulation cycle slice by slice."""

    dead_time_s: float

    def expected_counts_modulated(
        self, point_photons, point_channel, slice_points, slice_fraction
    ) -> np.ndarray:
        """``(point, y, x)`` photons -> ``(band, y, x)`` mean counts."""
        ...

    def count_variance_modulated(
        self, point_photons, point_channel, slice_points, slice_fraction
    ) -> np.ndarray:
        """``(band, y, x)`` count variance (sub-Poisson under dead time)."""
        ...

    def count_anticorrelation_modulated(
        self, point_photons, point_channel, slice_points, slice_fraction
    ) -> np.ndarray | None:
        """``(band, y, x)`` anticorrelation vector of a pixel's bins, or None."""
        ...

    def detect_modulated(
        self, point_photons, point_channel, slice_points, slice_fraction, rng
    ) -> np.ndarray:
        """One noisy ``(band, y, x)`` frame."""
        ...


@runtime_checkable
class SoapySampledMember(Protocol):
    """A wavefront-sensor member that runs inside Soapy: it says how Soapy's phase grid
    (``pupilSize``) and ``nxSubaps`` set its sampling keys."""

    def soapy_sampling(self, pupil_size: int, n_subaps: int) -> dict[str, Any]:
        """Its ``wfs`` sampling keys (ConfigError naming the key when they cannot be)."""
        ...


@runtime_checkable
class CorrelatedCounts(Protocol):
    """A detector whose energy bins of one pixel are correlated (they share its dead
    time): its covariance is ``diag(count_variance + u**2) - u u^T``."""

    def count_anticorrelation(self, counts: np.ndarray) -> np.ndarray | None:
        """``(band, y, x)`` anticorrelation vector ``u`` about mean ``counts``, or None."""
        ...


@runtime_checkable
class PixelCovarianceSignals(Protocol):
    """A signal model that takes the pixels' covariance through to the modes (rather
    than summing independent slope variances)."""

    def modal_noise_variance(
        self,
        frames: np.ndarray,
        independent_variance: np.ndarray,
        count_anticorrelation: np.ndarray | None,
        control_matrix: np.ndarray,
    ) -> np.ndarray:
        """``(n_modes,)`` noise variance [nm^2] of ``control_matrix @ signals``."""
        ...


@runtime_checkable
class EnergyResolvingMember(Protocol):
    """A detector member that sorts photons by energy (``info`` states how well)."""

    def band_confusion(self, channels: Any = None) -> list[list[float]]:
        """Rows = true band, columns = measured bin, from the spectra ``channels``."""
        ...


# ----------------------------------------------------------------------------- control


@runtime_checkable
class BandReduction(Protocol):
    """How detected bands become the frames the slopes are computed from."""

    type_name: ClassVar[str]
    #: True when each band keeps its own slopes (the interaction matrix stacks them).
    keeps_bands_apart: ClassVar[bool]

    def reduce(self, frames: np.ndarray) -> np.ndarray:
        """``(..., band, y, x)`` detected frames -> ``(..., band', y, x)``."""
        ...

    def sensed_bands(self, n_bands: int) -> tuple[int, ...]:
        """Indices of the bands whose light reaches the slopes."""
        ...

    def cache_key(self) -> list:
        """This reduction's part of the interaction-matrix cache key."""
        ...


@runtime_checkable
class Reconstructor(Protocol):
    """Interaction matrix -> control matrix."""

    type_name: ClassVar[str]
    #: True when the rows are weighted by the slope noise (the loop's gain estimator
    #: and compensation follow the same weighting).
    noise_weighted: ClassVar[bool]
    #: True when it is the plain or weighted least-squares inverse that on-line
    #: optical-gain compensation modifies.
    least_squares: ClassVar[bool]

    def control_matrix(
        self,
        interaction: np.ndarray,
        noise_variance: Callable[[], np.ndarray],
        mode_variance_nm2: Callable[[], np.ndarray],
    ) -> ControlMatrix:
        """The control matrix; it calls the providers only for what it needs.

        Parameters
        ----------
        interaction : numpy.ndarray
            ``(n_slopes, n_modes)`` slopes per nm RMS of each mode.
        noise_variance : callable
            ``() -> (n_slopes,)`` slope noise variance.
        mode_variance_nm2 : callable
            ``() -> (n_modes,)`` open-loop variance of each mode [nm^2] (costly).
        """
        ...
