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

from soapy_pwfs.families.protocols import BandReduction, Detector, SensorOptics, SignalModel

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
    ) -> None:
        self.band_groups = None if band_groups is None else np.asarray(band_groups, dtype=int)
        self.optics = optics
        self.signals = signals
        self.detector = detector
        self.photons_per_band = np.asarray(photons_per_band, dtype=float)
        self.reduction = reduction
        self.photon_noise = bool(photon_noise)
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

    def expected_frames(
        self, opd_nm: np.ndarray, photons_per_band: np.ndarray | None = None
    ) -> np.ndarray:
        """Noiseless detected counts (N, band, y, x) for a stack of OPDs.

        ``photons_per_band`` defaults to the sensor's flux.
        """
        flux = self.photons_per_band if photons_per_band is None else photons_per_band
        images = self.optics.intensities(opd_nm)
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
        """Mean photons per pixel arriving at the detector, (band, y, x) (the optics)."""
        return self.optics.intensity(opd_nm) * self.photons_per_band[:, None, None]

    def detect(
        self, photons: np.ndarray, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray]:
        """Detector frame and slopes from the photons of :meth:`photons`."""
        if self.photon_noise:
            frames = self.detector.detect(photons, rng)
        else:
            frames = self.detector.expected_counts(photons)
        frames = self._grouped(frames)
        return frames, self.slopes_from_frames(frames)

    def interaction_matrix(
        self,
        modes_opd: Callable[[np.ndarray], np.ndarray],
        n_modes: int,
        amplitude_nm: float,
        batch: int = 16,
        progress: ProgressCallback | None = None,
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
        """
        columns = []
        eye = np.eye(n_modes)
        for lo in range(0, n_modes, batch):
            hi = min(lo + batch, n_modes)
            opds = np.stack(
                [modes_opd(sign * amplitude_nm * eye[m]) for m in range(lo, hi) for sign in (1, -1)]
            )
            slopes = self.slopes_from_frames(self.expected_frames(opds, self.calibration_photons))
            columns.append((slopes[0::2] - slopes[1::2]).T / (2.0 * amplitude_nm))
            if progress is not None:
                progress(hi, n_modes)
        return np.concatenate(columns, axis=1)

    def slope_noise_variance(self) -> np.ndarray:
        """Photon (and read) noise variance of each slope at the current flux.

        The detector's noise model (:meth:`Detector.count_variance`) of the reference
        frames, reduced as the frames are, through the signal model.
        """
        reduce = self.reduction.reduce
        variance = reduce(self.detector.count_variance(self.reference_frames))
        return self.signals.noise_variance(reduce(self.reference_frames), variance).reshape(-1)
