"""Wavelength samples inside each band: a broadband pyramid as a sum of monochromatic ones.

A band of width ``w`` around ``c`` is cut into ``K`` sub-intervals; each is sensed by a
monochromatic pyramid at one wavelength inside it (its own phase ``2 pi OPD / lambda``,
modulation radius in lambda/D and dispersion offset). The band's image is the sum of
the sample images weighted by the photons each sub-interval receives, so the band
still sums to its photons. Two placements are offered:

* ``midpoint``: ``K`` equal sub-intervals of ``[c - w/2, c + w/2]``, each sensed at its
  centre (the shipped rule, docs/broadband.md: it is a partition of the band into
  sub-bands, so each sample *is* the light of its sub-interval, which the detector's
  true photon wavelengths and the dispersion model need);
* ``gauss_legendre``: the ``K`` Gauss-Legendre nodes of the band, sub-intervals of
  widths proportional to the node weights (each holds its node).

``K = 1`` with the ``midpoint`` rule is the band centre: today's model, and then
:meth:`SpectralSampling.combine` returns the images unchanged (bit for bit).
All wavelengths are in nm.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from soapy_pwfs.errors import ParameterError

SampleRule = Literal["midpoint", "gauss_legendre"]
SAMPLE_RULES: tuple[str, ...] = ("midpoint", "gauss_legendre")

#: Largest fractional width of one sample's sub-interval for the default sample count
#: (:func:`default_sample_count`). Measured in docs/broadband.md (10-60 % bands at 500
#: and 1700 nm): at 0.2 the interaction-matrix diagonal is within 2.4 % (largest mode;
#: 0.5 % median) of converged and the slopes of a 150 nm aberration within 2.1 %,
#: against up to 14 % and 6.5 % for the band centre alone; 0.1 gives ~1 %.
DEFAULT_SAMPLE_FRACTIONAL_WIDTH = 0.2

__all__ = [
    "DEFAULT_SAMPLE_FRACTIONAL_WIDTH",
    "SAMPLE_RULES",
    "SampleRule",
    "SpectralSampling",
    "default_sample_count",
    "sample_nodes",
]


def sample_nodes(
    lower_nm: float, upper_nm: float, n_samples: int, rule: SampleRule = "midpoint"
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sample wavelengths of one band and the sub-interval each stands for.

    Parameters
    ----------
    lower_nm, upper_nm : float
        Band edges [nm], ``0 < lower_nm < upper_nm``.
    n_samples : int
        Samples in the band, >= 1.
    rule : {"midpoint", "gauss_legendre"}
        Placement of the samples (module docstring).

    Returns
    -------
    wavelengths_nm : numpy.ndarray
        ``(K,)`` sample wavelengths [nm], ascending.
    edges_nm : numpy.ndarray
        ``(K + 1,)`` sub-interval edges [nm]; sample ``k`` stands for
        ``[edges[k], edges[k + 1])``, which contains it.
    fractions : numpy.ndarray
        ``(K,)`` quadrature weights of a flat spectrum (sub-interval width / band
        width), summing to 1.
    """
    lo, hi = float(lower_nm), float(upper_nm)
    if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 < lo < hi):
        raise ParameterError(
            "band_edges_nm", f"need 0 < lower < upper, finite (got {lo!r}, {hi!r})"
        )
    count = int(n_samples)
    if count != n_samples or count < 1:
        raise ParameterError("spectral_samples", f"must be an integer >= 1 (got {n_samples!r})")
    if rule not in SAMPLE_RULES:
        raise ParameterError("rule", f"must be one of {SAMPLE_RULES} (got {rule!r})")
    width = hi - lo
    if count == 1:
        # Exactly the band centre, as the model without samples computes it.
        centre = 0.5 * (lo + hi)
        return np.array([centre]), np.array([lo, hi]), np.ones(1)
    if rule == "midpoint":
        edges = lo + width * np.arange(count + 1) / count
        edges[-1] = hi
        return 0.5 * (edges[:-1] + edges[1:]), edges, np.full(count, 1.0 / count)
    x, w = np.polynomial.legendre.leggauss(count)
    fractions = 0.5 * w
    cumulative = np.concatenate(([0.0], np.cumsum(fractions)))
    cumulative[-1] = 1.0
    return lo + width * 0.5 * (x + 1.0), lo + width * cumulative, fractions


def default_sample_count(
    centre_nm: float,
    width_nm: float,
    max_fractional_width: float = DEFAULT_SAMPLE_FRACTIONAL_WIDTH,
) -> int:
    """Samples a band needs so that each sub-interval spans <= ``max_fractional_width``.

    Across a sub-interval of width ``w / K`` at ``lambda`` the modulation radius and
    lambda/D change by the fraction ``(w / K) / lambda``; the rule keeps that (taken at
    the band's blue edge, where it is largest) below ``max_fractional_width``.

    Parameters
    ----------
    centre_nm, width_nm : float
        Band centre and full width [nm].
    max_fractional_width : float
        Largest ``(w / K) / lambda_blue`` [dimensionless], > 0.
    """
    if not max_fractional_width > 0:
        raise ParameterError("max_fractional_width", f"must be > 0 (got {max_fractional_width!r})")
    blue = float(centre_nm) - 0.5 * float(width_nm)
    if not (blue > 0 and width_nm > 0):
        raise ParameterError(
            "width_nm", f"must be > 0 and < 2 x the centre (got {width_nm!r} at {centre_nm!r})"
        )
    return max(1, math.ceil(width_nm / blue / max_fractional_width - 1e-9))


@dataclass(frozen=True)
class SpectralSampling:
    """The wavelength samples of every band and the share of its photons each carries.

    Samples of all bands are listed one band after the other, blue to red; they are
    the "channels" a detector receives (an MKID sees each channel's true wavelengths).

    Attributes
    ----------
    band_centres_nm : numpy.ndarray
        ``(n_bands,)`` band centres [nm].
    band_of_sample : numpy.ndarray
        ``(n_samples,)`` band index of each sample.
    wavelengths_nm : numpy.ndarray
        ``(n_samples,)`` sample wavelengths [nm].
    lower_nm, upper_nm : numpy.ndarray
        ``(n_samples,)`` sub-interval each sample stands for [nm].
    weights : numpy.ndarray
        ``(n_samples,)`` share of its band's photons in each sample, summing to 1 per
        band (source spectrum x throughput x QE integrated over the sub-interval;
        flat: the sub-interval's fraction of the band).
    rule : str
        Placement rule of the samples.
    """

    band_centres_nm: np.ndarray
    band_of_sample: np.ndarray
    wavelengths_nm: np.ndarray
    lower_nm: np.ndarray
    upper_nm: np.ndarray
    weights: np.ndarray
    rule: str = "midpoint"

    @classmethod
    def from_bands(
        cls,
        centres_nm: Sequence[float],
        widths_nm: Sequence[float],
        samples_per_band: int | Sequence[int],
        rule: SampleRule = "midpoint",
        weights: Sequence[float] | None = None,
    ) -> SpectralSampling:
        """Samples of bands ``centre -+ width / 2``.

        Parameters
        ----------
        centres_nm, widths_nm : sequence of float
            Band centres and full widths [nm]; bands strictly ascending, not
            overlapping.
        samples_per_band : int or sequence of int
            One count for all bands or one per band, each >= 1.
        rule : {"midpoint", "gauss_legendre"}
            Placement of the samples.
        weights : sequence of float, optional
            ``(n_samples,)`` photon share of every sample (normalised here per band);
            default a flat spectrum per nm (the quadrature fractions).
        """
        centres = np.asarray(centres_nm, dtype=float)
        widths = np.asarray(widths_nm, dtype=float)
        if centres.ndim != 1 or centres.size == 0 or widths.shape != centres.shape:
            raise ParameterError(
                "widths_nm", f"needs one width per band ({centres.size}), got {widths.size}"
            )
        counts = _counts(samples_per_band, centres.size)
        lower, upper = centres - 0.5 * widths, centres + 0.5 * widths
        if np.any(upper[:-1] > lower[1:] + 1e-9 * upper[:-1]):
            raise ParameterError("widths_nm", "bands must not overlap")
        parts = [
            sample_nodes(lo, hi, k, rule) for lo, hi, k in zip(lower, upper, counts, strict=True)
        ]
        # A band of one sample is sensed at its centre itself, not at (lo + hi) / 2
        # rounded: the model without samples, bit for bit.
        waves = np.concatenate(
            [[c] if k == 1 else p[0] for c, k, p in zip(centres, counts, parts, strict=True)]
        )
        band_of_sample = np.repeat(np.arange(centres.size), counts)
        sub_lo = np.concatenate([p[1][:-1] for p in parts])
        sub_hi = np.concatenate([p[1][1:] for p in parts])
        flat = np.concatenate([p[2] for p in parts])
        share = flat if weights is None else np.asarray(weights, dtype=float)
        share = _normalised_per_band(share, band_of_sample, centres.size)
        return cls(centres, band_of_sample, waves, sub_lo, sub_hi, share, rule)

    @property
    def n_bands(self) -> int:
        """Number of bands."""
        return int(self.band_centres_nm.size)

    @property
    def n_samples(self) -> int:
        """Number of samples of all bands."""
        return int(self.wavelengths_nm.size)

    @property
    def samples_per_band(self) -> np.ndarray:
        """``(n_bands,)`` samples in each band."""
        return np.bincount(self.band_of_sample, minlength=self.n_bands)

    @property
    def is_band_centres(self) -> bool:
        """One sample per band, at its centre: the model without spectral sampling."""
        return self.n_samples == self.n_bands

    def with_weights(self, weights: Sequence[float]) -> SpectralSampling:
        """The same samples with other photon shares (normalised per band)."""
        share = _normalised_per_band(
            np.asarray(weights, dtype=float), self.band_of_sample, self.n_bands
        )
        return SpectralSampling(
            self.band_centres_nm,
            self.band_of_sample,
            self.wavelengths_nm,
            self.lower_nm,
            self.upper_nm,
            share,
            self.rule,
        )

    def combine(self, images: np.ndarray, axis: int = -3) -> np.ndarray:
        """Band images from sample images: each band's weighted sum of its samples.

        Parameters
        ----------
        images : numpy.ndarray
            Sample images with the sample axis at ``axis`` (default ``(..., sample, y,
            x)``), each normalised as the propagator makes them.

        Returns
        -------
        numpy.ndarray
            The same array with the sample axis replaced by the band axis; returned
            unchanged (the same object) when every band has one sample.
        """
        if self.is_band_centres:
            return images
        moved = np.moveaxis(images, axis, 0)
        out = np.zeros((self.n_bands, *moved.shape[1:]), dtype=moved.dtype)
        for s in range(self.n_samples):
            out[self.band_of_sample[s]] += self.weights[s] * moved[s]
        return np.moveaxis(out, 0, axis)


def _counts(samples_per_band: int | Sequence[int], n_bands: int) -> np.ndarray:
    if np.isscalar(samples_per_band):
        values = [samples_per_band] * n_bands
    else:
        values = list(samples_per_band)  # type: ignore[arg-type]
        if len(values) == 1:
            values = values * n_bands
    if len(values) != n_bands:
        raise ParameterError(
            "spectral_samples", f"needs 1 value or one per band ({n_bands}), got {len(values)}"
        )
    counts = np.asarray(values)
    if counts.dtype.kind not in "iu" and not np.all(counts == np.round(counts)):
        raise ParameterError("spectral_samples", f"must be integers (got {values})")
    counts = counts.astype(int)
    if np.any(counts < 1):
        raise ParameterError("spectral_samples", f"must all be >= 1 (got {counts.tolist()})")
    return counts


def _normalised_per_band(share: np.ndarray, band_of_sample: np.ndarray, n_bands: int) -> np.ndarray:
    if share.shape != band_of_sample.shape:
        raise ParameterError(
            "weights", f"needs one weight per sample ({band_of_sample.size}), got {share.size}"
        )
    if not np.all(np.isfinite(share)) or np.any(share < 0):
        raise ParameterError("weights", "must be finite and >= 0")
    totals = np.bincount(band_of_sample, weights=share, minlength=n_bands)
    # A band without light keeps flat shares: its image still sums to 1.
    counts = np.bincount(band_of_sample, minlength=n_bands)
    safe = np.where(totals > 0, totals, 1.0)
    out = np.where(totals[band_of_sample] > 0, share / safe[band_of_sample], 0.0)
    empty = totals[band_of_sample] <= 0
    out[empty] = 1.0 / counts[band_of_sample][empty]
    return out
