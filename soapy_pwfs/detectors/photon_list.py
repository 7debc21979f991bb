"""Time-stamped MKID events of one frame: their record layout, drawing and histogram.

An MKID reports every detected photon as an event (time, pixel, measured bin). For
one frame of known mean photons, :func:`draw_photon_list` draws the photons (Poisson
per channel and pixel), their uniform arrival times, the exact non-paralyzable dead
time of each pixel in time (:func:`non_paralyzable_keep`), each photon's measured
energy and bin (:class:`~soapy_pwfs.detectors.energy_binning.EnergyBinning`), and the
dark and hot-pixel events; :func:`frame_from_photon_list` bins events back into a
frame. Successive slices of any length, with dead time carried across them, are the
:class:`~soapy_pwfs.detectors.photon_stream.PhotonStream`'s.

Times in s, wavelengths in nm, pixels as (y, x) indices.
"""

from __future__ import annotations

import numpy as np

from soapy_pwfs.detectors.energy_binning import EnergyBinning

__all__ = ["PHOTON_DTYPE", "draw_photon_list", "frame_from_photon_list", "non_paralyzable_keep"]


#: Record layout returned by :func:`draw_photon_list`: ``band`` is the measured
#: bin, ``wavelength_nm`` the photon's true wavelength (NaN for a dark or hot-pixel
#: event, which is no photon) and ``measured_wavelength_nm`` what the MKID reads.
PHOTON_DTYPE = np.dtype(
    [
        ("time_s", np.float64),
        ("y", np.int32),
        ("x", np.int32),
        ("band", np.int32),
        ("wavelength_nm", np.float64),
        ("measured_wavelength_nm", np.float64),
    ]
)


def draw_photon_list(
    mean: np.ndarray,
    false_mean: np.ndarray,
    frame_time_s: float,
    dead_time_s: float,
    binning: EnergyBinning,
    rng: np.random.Generator,
    t0: float,
) -> np.ndarray:
    """Draw the detected events of one frame of an MKID array.

    The photon-list model of :meth:`~soapy_pwfs.detectors.mkid.MKIDDetector.photon_list`.

    Parameters
    ----------
    mean : numpy.ndarray
        ``(channel, y, x)`` mean registered photons (after QE) per frame of each
        working pixel.
    false_mean : numpy.ndarray
        ``(y * x,)`` mean dark and hot-pixel events per frame of each pixel.
    frame_time_s, dead_time_s : float
        Frame time and non-paralyzable dead time [s].
    binning : EnergyBinning
        The detector's energy measurement (measured wavelength and bin of a photon).
    rng : numpy.random.Generator
        Source of all randomness (counts, times, energy errors).
    t0 : float
        Start time of the frame [s].

    Returns
    -------
    numpy.ndarray
        Structured array of :data:`PHOTON_DTYPE`, sorted by time: ``time_s`` [s],
        ``y``, ``x`` [pixel], ``band`` (measured band index), ``wavelength_nm`` (true
        wavelength [nm]) and ``measured_wavelength_nm`` (measured wavelength [nm];
        ``inf`` for a measured energy <= 0). Dark and hot-pixel events get a
        uniformly random band, that band's centre as measured wavelength and NaN as
        true wavelength.

    Notes
    -----
    Each pixel starts the frame live; dead time is applied exactly (a photon
    arriving less than tau after the last detected photon of the same pixel is
    lost) to the photons only, matching the frame model. Photons measured
    outside finite outer band edges are rejected after causing dead time.
    """
    nb = binning.n_bins
    ny, nx = mean.shape[1:]
    npix = ny * nx

    n_per = rng.poisson(mean).ravel()
    idx = np.repeat(np.arange(n_per.size), n_per)
    true_band = idx // npix
    pix = idx % npix
    t_local = rng.random(idx.size) * frame_time_s

    if dead_time_s > 0.0 and idx.size:
        keep = non_paralyzable_keep(pix, t_local, dead_time_s, frame_time_s)
        true_band, pix, t_local = true_band[keep], pix[keep], t_local[keep]

    wl_true, wl_meas, band_meas = binning.measure(true_band, rng)
    ok = band_meas >= 0
    true_band, pix, t_local = true_band[ok], pix[ok], t_local[ok]
    wl_true, wl_meas, band_meas = wl_true[ok], wl_meas[ok], band_meas[ok]

    if np.any(false_mean > 0.0):
        n_false = rng.poisson(false_mean)
        f_pix = np.repeat(np.arange(npix), n_false)
        f_band = rng.integers(0, nb, size=f_pix.size)
        f_t = rng.random(f_pix.size) * frame_time_s
        pix = np.concatenate((pix, f_pix))
        t_local = np.concatenate((t_local, f_t))
        band_meas = np.concatenate((band_meas, f_band))
        wl_meas = np.concatenate((wl_meas, binning.band_wavelengths_nm[f_band]))
        wl_true = np.concatenate((wl_true, np.full(f_band.size, np.nan)))

    order = np.argsort(t_local, kind="stable")
    out = np.empty(order.size, dtype=PHOTON_DTYPE)
    out["time_s"] = t0 + t_local[order]
    out["y"] = pix[order] // nx
    out["x"] = pix[order] % nx
    out["band"] = band_meas[order]
    out["wavelength_nm"] = wl_true[order]
    out["measured_wavelength_nm"] = wl_meas[order]
    return out


def non_paralyzable_keep(pix: np.ndarray, t: np.ndarray, tau: float, span: float) -> np.ndarray:
    """Mask of events surviving a non-paralyzable dead time, per pixel.

    Every pixel's first event is detected; each detected event's successor is the
    first event of the same pixel at least ``tau`` later. Following these links
    from all pixels at once needs at most ``span / tau + 1`` vectorised steps,
    however high the incident rate.
    """
    # One sortable key per event; pixels are separated by more than tau so a
    # search for "t + tau" never lands inside the next pixel's events.
    stride = span + 2.0 * tau
    key = pix.astype(np.float64) * stride + t
    order = np.argsort(key, kind="stable")
    key_s = key[order]
    pix_s = pix[order]
    nxt = np.searchsorted(key_s, key_s + tau, side="left")
    in_range = nxt < key_s.size
    same_pix = np.zeros(key_s.size, dtype=bool)
    same_pix[in_range] = pix_s[nxt[in_range]] == pix_s[in_range]
    nxt = np.where(same_pix, nxt, -1)

    keep_s = np.zeros(key_s.size, dtype=bool)
    frontier = np.flatnonzero(np.r_[True, pix_s[1:] != pix_s[:-1]])
    while frontier.size:
        keep_s[frontier] = True
        frontier = nxt[frontier]
        frontier = frontier[frontier >= 0]
    keep = np.empty_like(keep_s)
    keep[order] = keep_s
    return keep


def frame_from_photon_list(
    photon_list: np.ndarray, shape: tuple[int, int], n_bands: int
) -> np.ndarray:
    """Histogram a photon list back into a ``(band, y, x)`` count cube.

    Parameters
    ----------
    photon_list : numpy.ndarray
        Structured array with at least the fields ``y``, ``x`` and ``band``
        (see :data:`PHOTON_DTYPE`).
    shape : tuple of int
        Detector shape ``(ny, nx)`` [pixels].
    n_bands : int
        Number of measured bands.

    Returns
    -------
    numpy.ndarray
        ``(n_bands, ny, nx)`` float64 counts per pixel.
    """
    ny, nx = (int(s) for s in shape)
    y = np.asarray(photon_list["y"], dtype=np.int64)
    x = np.asarray(photon_list["x"], dtype=np.int64)
    b = np.asarray(photon_list["band"], dtype=np.int64)
    if y.size and (
        y.min() < 0
        or y.max() >= ny
        or x.min() < 0
        or x.max() >= nx
        or b.min() < 0
        or b.max() >= n_bands
    ):
        raise ValueError(
            f"photon_list has coordinates outside shape={shape}, n_bands={n_bands}; "
            "pass the shape and band count of the detector that produced it"
        )
    flat = (b * ny + y) * nx + x
    counts = np.bincount(flat, minlength=n_bands * ny * nx)
    return counts.reshape(n_bands, ny, nx).astype(np.float64)
