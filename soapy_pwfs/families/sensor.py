"""The wavefront sensor as the loop sees it: any sensor's optics, read by a detector.

:class:`PolychromaticSensor` wraps the noiseless optics and the signal model of any
member of the wavefront-sensor family (``wfs.type``; the pyramid ships) with what every
sensor shares: the photon flux of each band, the detector (its counts and its noise
model), the band reduction (how the detected bands reach the signals) and calibration.
``optics`` stays pure (noiseless images that sum to 1); calibration goes through the
same path without noise, so interaction matrices match what the loop measures.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from soapy_pwfs.families.protocols import (
    BandReduction,
    CorrelatedCounts,
    DeadTimeDetector,
    Detector,
    PixelCovarianceSignals,
    PointResolvedOptics,
    SensorOptics,
    SignalModel,
)
from soapy_pwfs.optics.spectral import SpectralSampling

ProgressCallback = Callable[[int, int], None]


class PolychromaticSensor:
    """A wavefront sensor's optics over several bands, read by a detector: one slope vector.

    Parameters
    ----------
    optics : SensorOptics
        Noiseless images of every band (any number; one band is a monochromatic sensor).
    signals : SignalModel
        Detector frames -> signals (slopes), one channel per reduced band.
    detector : Detector
        Counts and noise model (MKIDDetector, CCDDetector, ...).
    photons_per_band : numpy.ndarray
        Mean photons per frame entering the pupil in each band.
    reduction : BandReduction
        How the detected bands become the frames the signals are computed from.
    photon_noise : bool
        False gives noiseless (expected) frames.
    band_groups : numpy.ndarray, optional
        Measured band of each detected band: detected frames are summed into these
        groups before the reduction (an MKID whose energy bins hold several simulated
        sub-bands). None: one measured band per detected band.
    sampling : SpectralSampling, optional
        The wavelength samples inside the bands with their photon shares: the detector
        then receives one image per sample (``optics.channel_intensities``), each with
        its band's photons times its share. None: one image per band.

    Notes
    -----
    A detector with dead time (``dead_time_s > 0`` and ``expected_counts_modulated``)
    behind optics that give each modulation point's image (``point_intensities``)
    sees the light point by point through the modulation cycle: the dead-time loss
    follows each pixel's instantaneous rate, not the cycle mean (docs/broadband.md).
    """

    def __init__(
        self,
        optics: SensorOptics,
        signals: SignalModel,
        detector: Detector,
        photons_per_band: np.ndarray,
        reduction: BandReduction,
        photon_noise: bool = True,
        band_groups: np.ndarray | None = None,
        sampling: SpectralSampling | None = None,
    ) -> None:
        self.band_groups = None if band_groups is None else np.asarray(band_groups, dtype=int)
        self.optics = optics
        self.signals = signals
        self.detector = detector
        self.sampling = sampling
        self.photons_per_band = np.asarray(photons_per_band, dtype=float)
        self.reduction = reduction
        self.photon_noise = bool(photon_noise)
        self._modulated = _ModulatedDetection.of(optics, detector)
        # Calibration (reference slopes, interaction matrix) is noiseless and normalised,
        # so a linear detector makes it independent of the absolute flux. Without any
        # light it uses one photon per band, as an internal calibration source would.
        self.calibration_photons = (
            self.photons_per_band
            if self.photons_per_band.sum() > 0
            else np.ones_like(self.photons_per_band)
        )
        flat = np.zeros(np.shape(optics.pupil))
        self.reference_frames = self.expected_frames(flat[None])[0]
        calibration_flat = self.expected_frames(flat[None], self.calibration_photons)[0]
        self.signals.set_reference(self.reduction.reduce(calibration_flat))

    @property
    def n_channels(self) -> int:
        """Channels of the slope vector (bands after the reduction)."""
        return self.reduction.reduce(self.reference_frames).shape[0]

    @property
    def n_slopes(self) -> int:
        """Length of the slope vector."""
        return self.n_channels * self.signals.n_slopes

    @property
    def channel_slices(self) -> list[slice]:
        """Slice of the slope vector belonging to each reduced channel (band)."""
        n = self.signals.n_slopes
        return [slice(i * n, (i + 1) * n) for i in range(self.n_channels)]

    @property
    def photons_per_channel(self) -> np.ndarray:
        """Mean photons per frame of each image the detector receives (band or sample)."""
        return self._channel_flux(self.photons_per_band)

    def _channel_flux(self, per_band: np.ndarray) -> np.ndarray:
        if self.sampling is None:
            return per_band
        return per_band[self.sampling.band_of_sample] * self.sampling.weights

    def _images(self, opd_nm: np.ndarray) -> np.ndarray:
        """(N, channel, y, x) noiseless images of the detector's channels."""
        if self.sampling is None:
            return self.optics.intensities(opd_nm)
        return self.optics.channel_intensities(opd_nm)

    def expected_frames(
        self, opd_nm: np.ndarray, photons_per_band: np.ndarray | None = None
    ) -> np.ndarray:
        """Noiseless detected counts (N, band, y, x) for a stack of OPDs.

        ``photons_per_band`` defaults to the sensor's flux.
        """
        flux = self.photons_per_band if photons_per_band is None else photons_per_band
        if self._modulated is not None:
            flux = self._channel_flux(np.asarray(flux, dtype=float))
            opds = np.asarray(opd_nm).reshape(-1, *np.shape(opd_nm)[-2:])
            return self._grouped(np.stack([self._modulated.expected(opd, flux) for opd in opds]))
        return self.frames_from_images(self._images(opd_nm), flux)

    @property
    def images_suffice(self) -> bool:
        """Whether the detected frames follow from the channels' cycle-mean images alone
        (:meth:`frames_from_images`); not so with dead time through the modulation."""
        return self._modulated is None

    def frames_from_images(self, images: np.ndarray, photons_per_band: np.ndarray) -> np.ndarray:
        """Noiseless detected counts (N, band, y, x) from the channels' noiseless images.

        ``images`` (N, channel, y, x), each channel summing to 1 (``optics`` output);
        the detector (its band confusion, QE, pixel yield) and the band groups act
        here, so sensors that share optics but not detectors can share the images
        (:func:`interaction_matrices`).
        """
        flux = self._channel_flux(np.asarray(photons_per_band, dtype=float))
        photons = images * flux[None, :, None, None]
        return self._grouped(np.stack([self.detector.expected_counts(p) for p in photons]))

    def _grouped(self, frames: np.ndarray) -> np.ndarray:
        """Sum (..., band, y, x) detected frames into the measured bands."""
        if self.band_groups is None:
            return frames
        n_groups = int(self.band_groups.max()) + 1
        out = np.zeros((*frames.shape[:-3], n_groups, *frames.shape[-2:]), dtype=frames.dtype)
        for band, group in enumerate(self.band_groups):
            out[..., group, :, :] += frames[..., band, :, :]
        return out

    def slopes_from_frames(self, frames: np.ndarray) -> np.ndarray:
        """(..., band, y, x) detected frames -> (..., n_slopes) slope vectors."""
        values = self.signals(self.reduction.reduce(frames))  # (..., channel, n)
        return values.reshape(*values.shape[:-2], -1)

    def measure(
        self,
        opd_nm: np.ndarray,
        rng: np.random.Generator,
        after_optics: Callable[[], object] | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Sense one frame: optics, detector, band reduction and slopes.

        Parameters
        ----------
        opd_nm : numpy.ndarray
            (n, n) residual OPD on the phase grid, nm.
        rng : numpy.random.Generator
            Source of the photon (and read) noise.
        after_optics : callable, optional
            Called once the optics are done, before detection. The loop starts its
            work that does not need the measurement (science image, next turbulence)
            here: the optics keep every core busy on their own, detection and slopes
            do not.

        Returns
        -------
        frames : numpy.ndarray
            (band, y, x) detected counts.
        slopes : numpy.ndarray
            (n_slopes,) slope vector.
        """
        photons = self.photons(opd_nm)
        if after_optics is not None:
            after_optics()
        return self.detect(photons, rng)

    def photons(self, opd_nm: np.ndarray) -> np.ndarray:
        """Mean photons per pixel arriving at the detector, (channel, y, x) (the optics);
        with dead time (point, y, x): each modulation point's, as if it lasted the frame."""
        if self._modulated is not None:
            return self._modulated.point_photons(opd_nm, self.photons_per_channel)
        if self.sampling is None:
            return self.optics.intensity(opd_nm) * self.photons_per_band[:, None, None]
        images = self.optics.channel_intensities(np.asarray(opd_nm)[None])[0]
        return images * self.photons_per_channel[:, None, None]

    def detect(
        self, photons: np.ndarray, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray]:
        """Detector frame and slopes from the photons of :meth:`photons`."""
        frames = self.detect_frames(photons, rng if self.photon_noise else None)
        return frames, self.slopes_from_frames(frames)

    def detect_frames(self, photons: np.ndarray, rng: np.random.Generator | None) -> np.ndarray:
        """Detector frame ``(band, y, x)`` from the photons of :meth:`photons` (each
        modulation point's, with dead time); the noiseless counts when ``rng`` is None."""
        if self._modulated is not None:
            frames = self._modulated.detect(photons, rng)
        elif rng is not None:
            frames = self.detector.detect(photons, rng)
        else:
            frames = self.detector.expected_counts(photons)
        return self._grouped(frames)

    def interaction_matrix(
        self,
        modes_opd: Callable[[np.ndarray], np.ndarray],
        n_modes: int,
        amplitude_nm: float,
        batch: int = 16,
        progress: ProgressCallback | None = None,
        modes: tuple[int, int] | None = None,
    ) -> np.ndarray:
        """Push-pull interaction matrix (n_slopes, n_modes), slopes per nm RMS.

        Parameters
        ----------
        modes_opd : callable
            ``modes_opd(commands) -> OPD`` (the DM), commands in nm RMS.
        n_modes : int
        amplitude_nm : float
            Push-pull amplitude, nm RMS.
        batch : int
            Modes propagated together (each gives a push and a pull OPD).
        progress : callable, optional
            Called with (modes done, n_modes).
        modes : (int, int), optional
            Only the columns ``first:stop`` (a calibration chunk); batches start at
            ``first``, so a chunk starting on a multiple of ``batch`` gives the columns
            the whole matrix has.
        """
        columns = []
        for opds in _pushpull_batches(modes_opd, n_modes, amplitude_nm, batch, progress, modes):
            frames = self.expected_frames(opds, self.calibration_photons)
            columns.append(_pushpull_columns(self.slopes_from_frames(frames), amplitude_nm))
        return np.concatenate(columns, axis=1)

    def slope_noise_variance(self) -> np.ndarray:
        """Photon (and read) noise variance of each slope at the current flux.

        The detector's noise model (:meth:`Detector.count_variance`) of the reference
        frames, reduced as the frames are, through the signal model.
        """
        reduce = self.reduction.reduce
        if self._modulated is not None:  # dead time follows the light through the cycle
            flat = np.zeros(np.shape(self.optics.pupil))
            counts = self._grouped(self._modulated.variance(flat, self.photons_per_channel))
        else:
            counts = self.detector.count_variance(self.reference_frames)
        variance = reduce(counts)
        return self.signals.noise_variance(reduce(self.reference_frames), variance).reshape(-1)

    def modal_noise_variance(self, control_matrix: np.ndarray) -> np.ndarray:
        """Noise variance of each mode a control matrix estimates at the current flux.

        Through the pixels when the signal model can (``modal_noise_variance`` of the
        slopes): every pixel's variance with the Sx / Sy pattern it enters, and the
        anticorrelation of one pixel's energy bins under dead time (the detector's
        ``count_anticorrelation``); else ``(C**2) @`` :meth:`slope_noise_variance`.

        Parameters
        ----------
        control_matrix : numpy.ndarray
            ``(n_modes, n_slopes)`` [nm RMS per slope unit].

        Returns
        -------
        numpy.ndarray
            ``(n_modes,)`` [nm^2].
        """
        control = np.asarray(control_matrix, dtype=float)
        if not isinstance(self.signals, PixelCovarianceSignals):
            return (control**2) @ self.slope_noise_variance()
        through_pixels = self.signals.modal_noise_variance
        if self._modulated is not None:
            flat = np.zeros(np.shape(self.optics.pupil))
            variance = self._modulated.variance(flat, self.photons_per_channel)
            anti = self._modulated.anticorrelation(flat, self.photons_per_channel)
            group = self._grouped
        else:  # the reference frames are grouped already
            variance = self.detector.count_variance(self.reference_frames)
            anti = None
            if isinstance(self.detector, CorrelatedCounts):
                anti = self.detector.count_anticorrelation(self.reference_frames)
            group = lambda frames: frames  # noqa: E731
        # Cov = diag(independent) - u u^T per pixel: both parts stay so through the sums
        # over bins that band groups and reductions make (Poisson-like sums of the
        # diagonal, u summed), where the full variance of a sum would not.
        independent = variance if anti is None else variance + anti**2
        reduce = self.reduction.reduce
        anti = None if anti is None else reduce(group(anti))
        return through_pixels(
            reduce(self.reference_frames), reduce(group(independent)), anti, control
        )


def interaction_matrices(
    sensors: list[PolychromaticSensor],
    modes_opd: Callable[[np.ndarray], np.ndarray],
    n_modes: int,
    amplitude_nm: float,
    batch: int = 16,
    progress: ProgressCallback | None = None,
    modes: tuple[int, int] | None = None,
) -> list[np.ndarray]:
    """The interaction matrices of several sensors behind one optics, from one optics pass.

    The costly part of a calibration is the optics (the channels' images of every push
    and pull); what differs between an MKID at several energy resolutions, a CCD and
    their band reductions acts on those images afterwards. Each matrix is the one
    :meth:`PolychromaticSensor.interaction_matrix` gives for its sensor alone, bit for
    bit (same batches, same operations).

    Parameters
    ----------
    sensors : list of PolychromaticSensor
        Sharing one ``optics`` object, none with dead time through the modulation
        (:attr:`PolychromaticSensor.images_suffice`).
    modes_opd, n_modes, amplitude_nm, batch, progress, modes
        As :meth:`PolychromaticSensor.interaction_matrix`.

    Raises
    ------
    ValueError
        For sensors behind different optics, or one whose frames the images do not fix.
    """
    if not sensors:
        return []
    optics = sensors[0].optics
    if any(s.optics is not optics for s in sensors):
        raise ValueError("interaction_matrices: the sensors must share one optics object")
    if not all(s.images_suffice for s in sensors):
        raise ValueError(
            "interaction_matrices: a detector with dead time sees the light point by point "
            "through the modulation; calibrate such a sensor on its own"
        )
    columns: list[list[np.ndarray]] = [[] for _ in sensors]
    for opds in _pushpull_batches(modes_opd, n_modes, amplitude_nm, batch, progress, modes):
        images = sensors[0]._images(opds)
        for sensor, out in zip(sensors, columns, strict=True):
            frames = sensor.frames_from_images(images, sensor.calibration_photons)
            out.append(_pushpull_columns(sensor.slopes_from_frames(frames), amplitude_nm))
    return [np.concatenate(c, axis=1) for c in columns]


def _pushpull_batches(modes_opd, n_modes, amplitude_nm, batch, progress, modes):
    """OPD stacks (push, pull, push, pull, ...) of ``batch`` modes at a time."""
    eye = np.eye(n_modes)
    first, stop = (0, n_modes) if modes is None else modes
    for lo in range(first, stop, batch):
        hi = min(lo + batch, stop)
        yield np.stack(
            [modes_opd(sign * amplitude_nm * eye[m]) for m in range(lo, hi) for sign in (1, -1)]
        )
        if progress is not None:
            progress(hi, n_modes)


def _pushpull_columns(slopes: np.ndarray, amplitude_nm: float) -> np.ndarray:
    """(n_slopes, modes) slopes per nm from interleaved push and pull slopes."""
    return (slopes[0::2] - slopes[1::2]).T / (2.0 * amplitude_nm)


class _ModulatedDetection:
    """Detection with dead time, point by point through the modulation cycle.

    The instantaneous rate of a pixel follows the modulation (the PSF sweeps the pupil
    images): the non-paralyzable loss is computed for each time slice of the cycle and
    summed, which the cycle-mean rate under-counts at the bright end.
    """

    def __init__(self, optics, detector) -> None:
        from soapy_pwfs.optics.submodulation import modulation_slices

        self.optics = optics
        self.detector = detector
        self.point_channel = optics.band_of_point
        self.slices = modulation_slices(optics.n_modulation_points)

    @classmethod
    def of(cls, optics, detector) -> _ModulatedDetection | None:
        """The modulated detection when the detector has dead time and the optics give
        each point's image; else None."""
        if (
            isinstance(detector, DeadTimeDetector)
            and detector.dead_time_s > 0.0
            and isinstance(optics, PointResolvedOptics)
        ):
            return cls(optics, detector)
        return None

    def point_photons(self, opd_nm: np.ndarray, flux: np.ndarray) -> np.ndarray:
        """(point, y, x) photons of each modulation point if it lasted the frame."""
        images = self.optics.point_intensities(np.asarray(opd_nm)[None])[0]
        return images * flux[self.point_channel, None, None]

    def expected(self, opd_nm: np.ndarray, flux: np.ndarray) -> np.ndarray:
        """(band, y, x) mean counts of one OPD."""
        return self.detector.expected_counts_modulated(
            self.point_photons(opd_nm, flux), self.point_channel, *self.slices
        )

    def anticorrelation(self, opd_nm: np.ndarray, flux: np.ndarray) -> np.ndarray | None:
        """(band, y, x) dead-time anticorrelation vector of the bins (None without)."""
        return self.detector.count_anticorrelation_modulated(
            self.point_photons(opd_nm, flux), self.point_channel, *self.slices
        )

    def variance(self, opd_nm: np.ndarray, flux: np.ndarray) -> np.ndarray:
        """(band, y, x) count variance of one OPD (the detector's dead-time statistics)."""
        return self.detector.count_variance_modulated(
            self.point_photons(opd_nm, flux), self.point_channel, *self.slices
        )

    def detect(self, point_photons: np.ndarray, rng: np.random.Generator | None) -> np.ndarray:
        """One frame from :meth:`point_photons` (expected counts when ``rng`` is None)."""
        if rng is None:
            return self.detector.expected_counts_modulated(
                point_photons, self.point_channel, *self.slices
            )
        return self.detector.detect_modulated(point_photons, self.point_channel, *self.slices, rng)
