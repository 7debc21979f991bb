"""The MKID frame model of modulated light: dead time through the modulation cycle.

A mixin of :class:`~soapy_pwfs.detectors.mkid.MKIDDetector` (the
``DeadTimeDetector`` capability, :mod:`soapy_pwfs.families.protocols`): it reads the
detector's QE, confusion matrix, dead time and readout.
"""

from __future__ import annotations

import numpy as np

from soapy_pwfs.detectors.checks import check_point_photons, check_rng
from soapy_pwfs.detectors.dead_time import modulated_detected_photons
from soapy_pwfs.detectors.mkid_events import MeanEvents, bin_anticorrelation


class ModulatedCounting:
    """Counts, their variance and anticorrelation, and noisy frames of modulated light."""

    def count_anticorrelation_modulated(
        self,
        point_photons: np.ndarray,
        point_channel: np.ndarray,
        slice_points: np.ndarray,
        slice_fraction: np.ndarray,
    ) -> np.ndarray | None:
        """:meth:`count_anticorrelation` for modulated light (each slice's Fano factor,
        as :meth:`count_variance_modulated`); None without dead time."""
        events = self._modulated_parts(point_photons, point_channel, slice_points, slice_fraction)
        return None if events.fano is None else bin_anticorrelation(events.photons, events.fano)

    def count_variance_modulated(
        self,
        point_photons: np.ndarray,
        point_channel: np.ndarray,
        slice_points: np.ndarray,
        slice_fraction: np.ndarray,
    ) -> np.ndarray:
        """Variance of each pixel's count per frame of modulated light, as
        :meth:`expected_counts_modulated` takes it: each slice's dead-time Fano factor
        (:func:`~soapy_pwfs.detectors.dead_time.modulated_dead_time_counts`), then the
        energy bins' share (:func:`~soapy_pwfs.detectors.dead_time.
        bin_variance_factor`); dark and hot-pixel counts Poisson. Without dead time,
        the expected counts (Poisson). The readout's count-rate limit is not in it."""
        events = self._modulated_parts(point_photons, point_channel, slice_points, slice_fraction)
        return events.variance()

    def expected_counts_modulated(
        self,
        point_photons: np.ndarray,
        point_channel: np.ndarray,
        slice_points: np.ndarray,
        slice_fraction: np.ndarray,
    ) -> np.ndarray:
        """Mean detected counts per frame with the dead time applied point by point.

        The frame model of a modulated sensor: the dead-time loss follows the
        instantaneous rate of each pixel through the modulation cycle
        (:func:`~soapy_pwfs.detectors.dead_time.modulated_dead_time_counts`); without
        dead time it equals :meth:`expected_counts` of the cycle-mean photons.

        Parameters
        ----------
        point_photons : numpy.ndarray
            ``(n_points, y, x)`` mean photons per frame arriving from each modulation
            point of each channel *if it lasted the whole frame* (its image times the
            channel's photons; the mean over a channel's points is the channel's
            cycle image).
        point_channel : numpy.ndarray
            ``(n_points,)`` channel of each point.
        slice_points, slice_fraction : numpy.ndarray
            The modulation's time slices: the point each channel shows in each slice
            and the slice durations / frame time
            (:func:`~soapy_pwfs.optics.submodulation.modulation_slices`).

        Returns
        -------
        numpy.ndarray
            ``(band, y, x)`` mean detected counts per pixel per frame (measured band).
        """
        return self._after_readout(
            self._modulated_events(point_photons, point_channel, slice_points, slice_fraction)
        )

    def _modulated_events(self, point_photons, point_channel, slice_points, slice_fraction):
        """Mean events per bin through the modulation cycle (before the readout)."""
        return self._modulated_parts(
            point_photons, point_channel, slice_points, slice_fraction
        ).mean

    def _modulated_parts(
        self, point_photons, point_channel, slice_points, slice_fraction
    ) -> MeanEvents:
        """The mean events of modulated light, with their dead-time statistics."""
        points, channel = check_point_photons(
            point_photons, point_channel, self.shape, self.n_input_channels
        )
        registered = self.input_qe[channel][:, None, None] * points
        detected, fano = modulated_detected_photons(
            registered,
            channel,
            self.n_input_channels,
            slice_points,
            slice_fraction,
            self.frame_time_s,
            self.dead_time_s,
            with_fano=True,
        )
        measured = np.tensordot(self.confusion_matrix, detected, axes=([0], [0]))
        return MeanEvents(
            measured, self._false_counts(), self.alive_mask, fano if self.dead_time_s > 0 else None
        )

    def detect_modulated(
        self,
        point_photons: np.ndarray,
        point_channel: np.ndarray,
        slice_points: np.ndarray,
        slice_fraction: np.ndarray,
        rng: np.random.Generator,
    ) -> np.ndarray:
        """One Poisson frame around :meth:`expected_counts_modulated` (the readout's
        count-rate limit drawn on the counts)."""
        rng = check_rng(rng)
        events = self._modulated_parts(point_photons, point_channel, slice_points, slice_fraction)
        return self._draw(events, rng)
