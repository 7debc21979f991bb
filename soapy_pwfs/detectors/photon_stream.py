"""Time-resolved MKID read-out: the detected photons of successive time slices.

:class:`PhotonStream` draws, slice after slice, the photons of an
:class:`~soapy_pwfs.detectors.mkid.MKIDDetector` with continuous arrival times,
carries each pixel's dead time across slices, quantises the reported times to the
read-out sample period and bounds memory by cutting bright slices into chunks. The
arrival times, band labels and dead time of each pixel are one compiled kernel.

Times in s, wavelengths in nm, means in photons per pixel per slice.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from soapy_pwfs.detectors.checks import check_photons, check_positive_finite, check_rng
from soapy_pwfs.detectors.energy_binning import EnergyBinning
from soapy_pwfs.detectors.photon_list import PHOTON_DTYPE
from soapy_pwfs.detectors.pixel_defects import PixelDefects
from soapy_pwfs.runtime.compiled import compiled

__all__ = ["PhotonStream", "StreamedArray"]


class StreamedArray(Protocol):
    """What the stream reads of the array it draws for (an
    :class:`~soapy_pwfs.detectors.mkid.MKIDDetector`, which builds its stream: the
    stream does not import it)."""

    shape: tuple[int, int]
    n_input_channels: int
    n_output_bands: int
    #: QE of each input channel.
    input_qe: np.ndarray
    alive_mask: np.ndarray
    dead_time_s: float
    pixel_defects: PixelDefects
    energy_binning: EnergyBinning
    band_wavelengths_nm: np.ndarray


class PhotonStream:
    """Time-resolved read-out of an MKID array: the detected photons of successive slices.

    The caller gives, for each time slice ``[t, t + duration)``, the mean photons that
    arrive per band and pixel during it (the light may change from slice to slice:
    modulation sub-steps, turbulence). Photons are drawn per band and pixel (Poisson),
    at uniform continuous arrival times within the slice, pass the QE, make the pixel
    blind for the dead time (non-paralyzable, per pixel, carried across slices), get a
    measured energy (band confusion) and are reported at the read-out sample at which
    they arrived (``floor(t / sample_period) * sample_period``).

    Parameters
    ----------
    detector : StreamedArray
        Pixels, bands, QE, energy resolution, dead time, dark and hot pixels.
    sample_period_s : float
        Read-out sample period [s] (1e-6: the 1 MHz MKID read-out).
    chunk_photons : int
        Largest number of photons drawn at once; a brighter slice is cut into equal
        sub-slices (exact: Poisson splitting), so memory stays bounded whatever the flux.

    Notes
    -----
    Dead time acts on the continuous arrival time (the resonator recovers in
    continuous time), so the detected rate follows m = n / (1 + n tau) exactly; only
    the reported time stamp is quantised. Dark and hot-pixel events do not cause dead
    time, as in :meth:`~soapy_pwfs.detectors.mkid.MKIDDetector.photon_list`.
    """

    def __init__(
        self, detector: StreamedArray, sample_period_s: float = 1e-6, chunk_photons: int = 2**18
    ) -> None:
        self.detector = detector
        self.sample_period_s = check_positive_finite(sample_period_s, "sample_period_s")
        if int(chunk_photons) < 1:
            raise ValueError(f"chunk_photons must be >= 1 (got {chunk_photons!r})")
        self.chunk_photons = int(chunk_photons)
        self._false_rate_hz = (detector.pixel_defects.false_rate_hz() * detector.alive_mask).ravel()
        self.reset()

    def reset(self) -> None:
        """Every pixel live; no photon seen yet."""
        ny, nx = self.detector.shape
        self._live_from_s = np.full(ny * nx, -np.inf)
        self.photons_arrived = 0
        self.photons_lost_dead_time = 0

    def slice_events(
        self,
        photons: np.ndarray,
        t_start_s: float,
        duration_s: float,
        rng: np.random.Generator,
    ):
        """Detected events of one time slice, in time-sorted chunks.

        Parameters
        ----------
        photons : numpy.ndarray
            ``(band, y, x)`` mean photons arriving per pixel during the slice.
        t_start_s : float
            Start of the slice [s]; slices must be given in time order.
        duration_s : float
            Length of the slice [s], > 0.
        rng : numpy.random.Generator
            Source of all randomness.

        Yields
        ------
        numpy.ndarray
            Structured arrays of
            :data:`~soapy_pwfs.detectors.photon_list.PHOTON_DTYPE` (``time_s`` quantised to the
            sample period), each sorted by time, consecutive in time.
        """
        det = self.detector
        rng = check_rng(rng)
        p = check_photons(photons, (det.n_input_channels, *det.shape))
        duration = check_positive_finite(duration_s, "duration_s")
        mean = (det.input_qe[:, None, None] * p * det.alive_mask).ravel()
        false_mean = self._false_rate_hz * duration
        total = float(mean.sum() + false_mean.sum())
        n_chunks = max(1, math.ceil(total / self.chunk_photons))
        step = duration / n_chunks
        if n_chunks > 1:
            mean = mean / n_chunks
            false_mean = false_mean / n_chunks
        for i in range(n_chunks):
            yield self._draw(mean, false_mean, float(t_start_s) + i * step, step, rng)

    def _draw(
        self,
        mean: np.ndarray,
        false_mean: np.ndarray,
        t0: float,
        span: float,
        rng: np.random.Generator,
    ) -> np.ndarray:
        det = self.detector
        nb = det.n_output_bands
        n_in = det.n_input_channels
        ny, nx = det.shape
        npix = ny * nx
        # Counts per (pixel, channel), pixel-major; the kernel dates them and applies
        # the dead time pixel by pixel in time order.
        counts = rng.poisson(mean.reshape(n_in, npix).T.ravel())
        total = int(counts.sum())
        per_pixel = counts.reshape(npix, n_in).sum(axis=1)
        scratch = np.empty(int(per_pixel.max()) + 1 if total else 1)
        t_local = np.empty(total)
        pix = np.empty(total, dtype=np.int64)
        true_band = np.empty(total, dtype=np.int64)
        kept, lost = _draw_pixel_events(
            rng, counts, n_in, span, t0, det.dead_time_s, self._live_from_s, scratch,
            t_local, pix, true_band,
        )  # fmt: skip
        self.photons_arrived += total
        self.photons_lost_dead_time += lost
        t_local, pix, true_band = t_local[:kept], pix[:kept], true_band[:kept]

        wl_true, wl_meas, band_meas = det.energy_binning.measure(true_band, rng)
        ok = band_meas >= 0
        if not ok.all():
            pix, t_local, band_meas = pix[ok], t_local[ok], band_meas[ok]
            wl_true, wl_meas = wl_true[ok], wl_meas[ok]

        if np.any(false_mean > 0.0):
            n_false = rng.poisson(false_mean)
            f_pix = np.repeat(np.arange(npix), n_false)
            f_band = rng.integers(0, nb, size=f_pix.size)
            pix = np.concatenate((pix, f_pix))
            t_local = np.concatenate((t_local, rng.random(f_pix.size) * span))
            band_meas = np.concatenate((band_meas, f_band))
            wl_meas = np.concatenate((wl_meas, det.band_wavelengths_nm[f_band]))
            wl_true = np.concatenate((wl_true, np.full(f_band.size, np.nan)))

        # The tiny offset keeps a time on a sample boundary in its own sample despite
        # round-off. Two stable radix sorts on 16-bit keys, O(n): by the true time at
        # span / 2**15 resolution, then by sample, so events sharing a sample stay in
        # their order of arrival (the fixed-count builder cuts frames inside a sample).
        ticks = np.floor((t0 + t_local) / self.sample_period_s + 1e-9)
        offset = ticks - (ticks.min() if ticks.size else 0.0)
        if offset.size and offset.max() >= 2**15:
            order = np.argsort(t_local, kind="stable")
        else:
            fine = np.minimum(t_local * (2**15 / span), 2**15 - 1).astype(np.int16)
            order = np.argsort(fine, kind="stable")
            order = order[np.argsort(offset[order].astype(np.int16), kind="stable")]
        out = np.empty(order.size, dtype=PHOTON_DTYPE)
        out["time_s"] = ticks[order] * self.sample_period_s
        pix_sorted = pix[order]
        out["y"] = pix_sorted // nx
        out["x"] = pix_sorted % nx
        out["band"] = band_meas[order]
        out["wavelength_nm"] = wl_true[order]
        out["measured_wavelength_nm"] = wl_meas[order]
        return out


@compiled()
def _draw_pixel_events(
    rng, counts, n_bands, span, t0, tau, live_from, scratch, out_t, out_pix, out_band
):  # pragma: no cover (numba)
    """Arrival times, band labels and non-paralyzable dead time, pixel by pixel.

    A pixel's ``n`` photons (``counts`` per band, pixel-major) get ``n`` sorted uniform
    times in ``[0, span)`` from ``n + 1`` exponential spacings (the order statistics,
    with no sort) and a random order of their band labels (an urn). A photon is
    detected if it arrives at or after the pixel's ``live_from`` (absolute time),
    which it then moves to ``t + tau``; ``live_from`` carries over to the next slice.
    Returns (events detected, photons lost to dead time).
    """
    kept = 0
    lost = 0
    remaining = np.empty(n_bands, dtype=np.int64)
    for p in range(live_from.size):
        n = 0
        for b in range(n_bands):
            remaining[b] = counts[p * n_bands + b]
            n += remaining[b]
        if n == 0:
            continue
        total = 0.0
        for i in range(n + 1):
            total += rng.exponential(1.0)
            scratch[i] = total
        scale = span / total
        live = live_from[p]
        left = n
        for i in range(n):
            band = 0
            if n_bands > 1:
                r = int(rng.random() * left)
                acc = remaining[0]
                while r >= acc:
                    band += 1
                    acc += remaining[band]
                remaining[band] -= 1
            left -= 1
            t = scratch[i] * scale
            if t0 + t >= live:
                out_t[kept] = t
                out_pix[kept] = p
                out_band[kept] = band
                kept += 1
                live = t0 + t + tau
            else:
                lost += 1
        live_from[p] = live
    return kept, lost
