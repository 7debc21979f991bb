"""Pupil images of the sub-steps of one modulation cycle (the photon-stream mode).

A modulation cycle of ``n`` points (per band) is cut into ``n_substeps`` equal runs of
consecutive points along the circle: sub-step ``s`` holds points ``s n / S`` to
``(s + 1) n / S - 1``, i.e. the part of the circle the tip-tilt mirror sweeps during
that fraction of the cycle. Each sub-step gets its own
:class:`~soapy_pwfs.optics.pyramid.PyramidPropagator` restricted to its points, so its
image is the average over those points and each band sums to 1. The mean of the
sub-step images is the full-cycle image exactly (equal point counts per sub-step).

With wavelength samples (:class:`~soapy_pwfs.optics.spectral.SpectralSampling`) the
images are per *channel* (sample), as the detector receives them.

:func:`modulation_slices` cuts the cycle into the finest time slices during which
every channel shows one modulation point: what the MKID frame model needs to apply the
dead time point by point (:meth:`~soapy_pwfs.detectors.mkid.MKIDDetector.expected_counts_modulated`
with :meth:`~soapy_pwfs.optics.polychromatic.PolychromaticPyramid.point_intensities`).
"""

from __future__ import annotations

import numpy as np

from soapy_pwfs.errors import ParameterError
from soapy_pwfs.optics.polychromatic import PolychromaticPyramid
from soapy_pwfs.optics.pyramid import PyramidPropagator


def modulation_slices(n_points_per_channel) -> tuple[np.ndarray, np.ndarray]:
    """Time slices of one modulation cycle with one modulation point per channel.

    Point ``k`` of a channel with ``P`` points stands for the part of the cycle from
    ``k / P`` to ``(k + 1) / P`` (the photon stream's convention: sub-step ``s`` holds
    points ``s P / S`` to ``(s + 1) P / S - 1``). Channels with different point counts
    change point at different times, so the slices are cut at every channel's
    boundaries.

    Parameters
    ----------
    n_points_per_channel : sequence of int
        Points on the circle of each channel (band or wavelength sample), >= 1.

    Returns
    -------
    slice_points : numpy.ndarray
        ``(n_slices, n_channels)`` index of the point each channel shows, counted over
        all channels' points in order (channel 0's first, as
        :meth:`~soapy_pwfs.optics.pyramid.PyramidPropagator.point_intensities` lists
        them).
    slice_fraction : numpy.ndarray
        ``(n_slices,)`` duration of each slice over the cycle, summing to 1.
    """
    counts = np.asarray(n_points_per_channel, dtype=np.int64)
    if counts.ndim != 1 or counts.size == 0 or np.any(counts < 1):
        raise ParameterError(
            "n_points_per_channel", f"must be >= 1, one per channel (got {counts.tolist()})"
        )
    first = np.concatenate(([0], np.cumsum(counts)[:-1]))
    # Boundaries k / P as exact fractions of a common denominator when it is small.
    lcm = int(np.lcm.reduce(counts))
    if lcm <= 1 << 20:
        ticks = np.unique(np.concatenate([np.arange(p) * (lcm // p) for p in counts]))
        starts = ticks / lcm
        index = (ticks[:, None] * counts[None, :]) // lcm
    else:
        starts = np.unique(np.concatenate([np.arange(p) / p for p in counts]).round(12))
        index = np.floor(starts[:, None] * counts[None, :] + 1e-9).astype(np.int64)
    fraction = np.diff(np.concatenate((starts, [1.0])))
    return first[None, :] + np.minimum(index, counts - 1), fraction


def substep_point_indices(n_points: int, n_substeps: int, substep: int) -> np.ndarray:
    """Indices of the modulation points swept during one sub-step.

    Parameters
    ----------
    n_points : int
        Points on the modulation circle of this band.
    n_substeps : int
        Sub-steps per cycle; must divide ``n_points``.
    substep : int
        0 .. n_substeps - 1.
    """
    if n_substeps < 1 or n_points % n_substeps:
        raise ParameterError(
            "n_substeps",
            f"must divide the {n_points} modulation points of every band (got {n_substeps})",
        )
    per = n_points // n_substeps
    return np.arange(substep * per, (substep + 1) * per)


class SubModulatedPyramid:
    """Images of each sub-step of the modulation cycle of a polychromatic pyramid.

    Parameters
    ----------
    pyramid : PolychromaticPyramid
        The full-cycle sensor (geometry, pupil, bands, points, backend are shared).
    n_substeps : int
        Sub-steps per modulation cycle, dividing every band's point count; 1 gives
        the full-cycle image as one sub-step.
    kernels : {"numba", "numpy"}
        Inner loops, as for the pyramid.
    """

    def __init__(
        self, pyramid: PolychromaticPyramid, n_substeps: int, kernels: str = "numba"
    ) -> None:
        self.pyramid = pyramid
        self.n_substeps = int(n_substeps)
        points = [int(p) for p in pyramid.n_modulation_points]
        for count in points:
            substep_point_indices(count, self.n_substeps, 0)  # validates divisibility
        full = pyramid.propagator
        if self.n_substeps == 1:
            self.propagators = [full]
        else:
            self.propagators = [
                PyramidPropagator(
                    pyramid.geometry,
                    pyramid.pupil,
                    full.wavelengths_nm,
                    pyramid.modulation_lambda_over_d,
                    points,
                    pyramid.backend,
                    method=full.method,
                    kernels=kernels,
                    chunk_bytes=full.chunk_bytes,
                    point_subsets=[
                        substep_point_indices(count, self.n_substeps, s) for count in points
                    ],
                    pupil_offset_px=full.pupil_offset_px,
                )
                for s in range(self.n_substeps)
            ]

    def intensity(self, opd_nm: np.ndarray, substep: int) -> np.ndarray:
        """Noiseless detector images (channel, y, x) of one sub-step, each summing to 1
        (channels: the bands, or their wavelength samples).

        Parameters
        ----------
        opd_nm : numpy.ndarray
            (n_phase, n_phase) residual OPD during the sub-step, nm.
        substep : int
            Position in the modulation cycle, 0 .. n_substeps - 1.
        """
        return self.propagators[int(substep) % self.n_substeps].intensities(opd_nm)[0]
