"""The wavefront sensor as the loop sees it: optics + detector + band scheme + slopes.

``optics`` stays pure (noiseless images that sum to 1); this module turns them into
detected counts with the photon flux and the detector, reduces the bands with the
chosen scheme and computes reference-subtracted slopes. Calibration goes through the
same path without noise, so interaction matrices match what the loop measures.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from soapy_pwfs.control.schemes import Scheme
from soapy_pwfs.optics.polychromatic import PolychromaticPyramid
from soapy_pwfs.optics.slopes import SlopeComputer, quadrant_images, valid_pixel_map

ProgressCallback = Callable[[int, int], None]


class PyramidSensor:
    """A polychromatic pyramid read by a detector, producing one slope vector.

    Parameters
    ----------
    pyramid : PolychromaticPyramid
        Optics (any number of bands; one band is a monochromatic sensor).
    detector : object
        ``expected_counts(photons)``, ``detect(photons, rng)`` and ``alive_mask``
        (MKIDDetector or CCDDetector).
    photons_per_band : numpy.ndarray
        Mean photons per frame entering the pupil in each band.
    scheme : Scheme
        How bands are combined.
    normalisation : {"global", "local"}
    valid_threshold : float
        Illuminated fraction for a valid pixel.
    photon_noise : bool
        False gives noiseless (expected) frames.
    band_groups : numpy.ndarray, optional
        Measured band of each detected band: detected frames are summed into these
        groups before the scheme (an MKID whose energy bins hold several simulated
        sub-bands). None: one measured band per detected band.
    """

    def __init__(
        self,
        pyramid: PolychromaticPyramid,
        detector,
        photons_per_band: np.ndarray,
        scheme: Scheme,
        normalisation: str = "global",
        valid_threshold: float = 0.5,
        photon_noise: bool = True,
        band_groups: np.ndarray | None = None,
    ) -> None:
        self.band_groups = None if band_groups is None else np.asarray(band_groups, dtype=int)
        self.pyramid = pyramid
        self.detector = detector
        self.photons_per_band = np.asarray(photons_per_band, dtype=float)
        self.scheme = scheme
        self.photon_noise = bool(photon_noise)
        self.valid = valid_pixel_map(
            pyramid.pupil, pyramid.geometry, valid_threshold, detector.alive_mask
        )
        self.slopes = SlopeComputer(pyramid.geometry, self.valid, normalisation)
        # Calibration (reference slopes, interaction matrix) is noiseless and normalised,
        # so a linear detector makes it independent of the absolute flux. Without any
        # light it uses one photon per band, as an internal calibration source would.
        self.calibration_photons = (
            self.photons_per_band
            if self.photons_per_band.sum() > 0
            else np.ones_like(self.photons_per_band)
        )
        flat = np.zeros((pyramid.geometry.n_phase,) * 2)
        self.reference_frames = self.expected_frames(flat[None])[0]
        calibration_flat = self.expected_frames(flat[None], self.calibration_photons)[0]
        self.slopes.set_reference(self.scheme.reduce(calibration_flat))

    @property
    def n_slopes(self) -> int:
        """Length of the slope vector."""
        n_channels = self.scheme.reduce(self.reference_frames).shape[0]
        return n_channels * self.slopes.n_slopes

    @property
    def channel_slices(self) -> list[slice]:
        """Slice of the slope vector belonging to each reduced channel (band)."""
        n = self.slopes.n_slopes
        count = self.scheme.reduce(self.reference_frames).shape[0]
        return [slice(i * n, (i + 1) * n) for i in range(count)]

    def expected_frames(
        self, opd_nm: np.ndarray, photons_per_band: np.ndarray | None = None
    ) -> np.ndarray:
        """Noiseless detected counts (N, band, y, x) for a stack of OPDs.

        ``photons_per_band`` defaults to the sensor's flux.
        """
        flux = self.photons_per_band if photons_per_band is None else photons_per_band
        images = self.pyramid.intensities(opd_nm)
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
        reduced = self.scheme.reduce(frames)
        values = self.slopes(reduced)  # (..., channel, 2 n_valid)
        return values.reshape(*values.shape[:-2], -1)

    def measure(
        self,
        opd_nm: np.ndarray,
        rng: np.random.Generator,
        after_optics: Callable[[], object] | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Sense one frame: optics, detector, band scheme and slopes (the loop's one call).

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
        return self.pyramid.intensity(opd_nm) * self.photons_per_band[:, None, None]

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

        For the global normalisation ``S = D / <N>`` with Poisson counts,
        ``var(S) = (N_pixel + 4 sigma_ro^2) / <N>^2`` where ``N_pixel`` is the
        four-pupil count at that pixel.
        """
        reduced = self.scheme.reduce(self.reference_frames)
        quads = quadrant_images(reduced, self.pyramid.geometry)[..., self.valid]
        total = quads.sum(axis=-2)  # (channel, n_valid)
        read = float(getattr(self.detector, "read_noise_e", 0.0))
        if self.slopes.normalisation == "global":
            norm = total.mean(axis=-1, keepdims=True)
        else:
            norm = total
        var = (np.maximum(total, 1e-12) + 4 * read**2) / np.maximum(norm, 1e-12) ** 2
        return np.concatenate([var, var], axis=-1).reshape(-1)
