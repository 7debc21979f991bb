"""An MKID's dated photons: one frame's photon list, and the stream of successive slices.

A mixin of :class:`~soapy_pwfs.detectors.mkid.MKIDDetector` (the ``PhotonCounter``
capability, :mod:`soapy_pwfs.families.protocols`).
"""

from __future__ import annotations

import math

import numpy as np

from soapy_pwfs.detectors.checks import check_photons, check_rng
from soapy_pwfs.detectors.photon_list import draw_photon_list
from soapy_pwfs.detectors.photon_stream import PhotonStream


class DatedPhotons:
    """Photon events with arrival times and measured energies."""

    def photon_stream(
        self, sample_period_s: float = 1e-6, chunk_photons: int = 2**18
    ) -> PhotonStream:
        """The time-resolved read-out of this array
        (:class:`~soapy_pwfs.detectors.photon_stream.PhotonStream`): the MKID is a
        ``PhotonCounter`` (:mod:`soapy_pwfs.families.protocols`)."""
        return PhotonStream(self, sample_period_s, chunk_photons)

    def photon_list(
        self, photons: np.ndarray, rng: np.random.Generator, t0_s: float = 0.0
    ) -> np.ndarray:
        """Draw the detected photon events of one frame.

        Parameters
        ----------
        photons : numpy.ndarray
            ``(band, y, x)`` mean photons arriving per pixel per frame.
        rng : numpy.random.Generator
            Source of all randomness (counts, times, energy errors).
        t0_s : float
            Start time of the frame [s]; arrival times are uniform in
            ``[t0_s, t0_s + frame_time_s)``.

        Returns
        -------
        numpy.ndarray
            Time-sorted events of :data:`~soapy_pwfs.detectors.photon_list.PHOTON_DTYPE`,
            dead time applied exactly, dark and hot-pixel events included (see
            :func:`~soapy_pwfs.detectors.photon_list.draw_photon_list`).
        """
        rng = check_rng(rng)
        if self.count_rate_limit.active:
            raise ValueError(
                "max_count_rate_hz: the photon list has no model of the readout's count-rate "
                "limit yet; use .inf for photon lists (the frame model applies it)"
            )
        p = check_photons(photons, (self.n_input_channels, *self.shape))
        t0 = float(t0_s)
        if not math.isfinite(t0):
            raise ValueError(f"t0_s must be finite (got {t0_s!r})")
        return draw_photon_list(
            self.input_qe[:, None, None] * p * self.alive_mask,
            (self._false_counts() * self.n_output_bands).ravel(),
            self.frame_time_s,
            self.dead_time_s,
            self.energy_binning,
            rng,
            t0,
        )
