"""On-line optical gains from the MKID's own bands (wavelength diversity).

Every band of an energy-resolving sensor measures the *same* residual. Band ``b``'s own
reconstructor on its own slopes gives, per KL mode ``i``,
``m_b,i = g_b,i t_i + n_b,i``: the true amplitude scaled by that band's optical gain,
plus photon noise. Photon noise is white and independent between bands, so the loop
cannot correlate this frame's noise with this frame's residual, and the ratio of second
moments between two bands needs no knowledge of the truth:

``r_b,i = <m_b,i m_ref,i> / (<m_ref,i^2> - sigma_ref,i^2) = g_b,i / g_ref,i``

with ``sigma_ref,i^2`` the predicted photon-noise variance of the reference band's modal
estimate. A ratio only gives *relative* gains; the absolute gains come from a model of
how the gain scales with wavelength for one residual:

``g_b,i = exp(-kappa_i (2 pi / lambda_b)^2)``

a Marechal-like loss of coherent energy, where ``kappa_i`` (nm^2) is the residual
variance "seen" by mode ``i`` (the same OPD is a phase variance
``kappa (2 pi / lambda)^2`` in every band). Then
``ln r_b,i = -kappa_i [(2 pi / lambda_b)^2 - (2 pi / lambda_ref)^2]``, and ``kappa_i`` is
the least-squares fit of the log ratios of all bands against the longest (reference)
band, clipped at 0 (no gain above 1). It is 0, hence every gain 1, in the linear
regime. The second moments are exponential moving averages with time constant
``time_constant_frames`` and are pooled over ``mode_pooling`` neighbouring modes on
each side (neighbouring KL modes have similar spatial frequency and optical gain);
pooling trades resolution across modes for noise.

Limits (measured in docs/optical_gains.md): (1) aliasing is *not* white: each band
aliases the uncorrected high orders differently, and the loop integrates the slowly
varying aliasing into the residual, so in closed loop the bands decorrelate and the
ratio reads low (gains under-estimated) even where the true gains are near 1. (2) In
the saturated (geometric) regime the pyramid responds to slopes nearly achromatically,
so the ratio tends to 1 and the model reads "gain 1" for both bands. (3) With MKID band
confusion the bands' noises are correlated, which biases the cross moment.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

#: Ratios below this are treated as this (a band that sees nothing of a mode).
MIN_RATIO = 0.01


def gain_model(kappa_nm2: np.ndarray, wavelengths_nm: Sequence[float]) -> np.ndarray:
    """Optical gains ``exp(-kappa (2 pi / lambda)^2)``; (modes,) -> (bands, modes)."""
    k2 = (2 * np.pi / np.asarray(wavelengths_nm, dtype=float)) ** 2
    return np.exp(-np.outer(k2, np.maximum(np.asarray(kappa_nm2, dtype=float), 0.0)))


def kappa_from_ratios(ratios: np.ndarray, wavelengths_nm: Sequence[float], ref: int) -> np.ndarray:
    """Least-squares ``kappa_i`` (nm^2) from gain ratios to the reference band.

    Parameters
    ----------
    ratios : numpy.ndarray
        (bands, modes) ``g_b / g_ref``; the reference row is ignored.
    wavelengths_nm : sequence of float
    ref : int
        Reference band (the longest wavelength).
    """
    k2 = (2 * np.pi / np.asarray(wavelengths_nm, dtype=float)) ** 2
    others = [b for b in range(len(k2)) if b != ref]
    x = (k2[others] - k2[ref])[:, None]  # > 0: shorter bands lose more
    y = np.log(np.clip(ratios[others], MIN_RATIO, None))
    kappa = -np.sum(x * y, axis=0) / np.sum(x * x)
    return np.maximum(kappa, 0.0)


def _pool(values: np.ndarray, half_width: int) -> np.ndarray:
    """Sum over a window of ``2 half_width + 1`` modes along the last axis (edges shrink)."""
    if half_width <= 0:
        return values
    csum = np.cumsum(values, axis=-1)
    csum = np.concatenate([np.zeros_like(csum[..., :1]), csum], axis=-1)
    n = values.shape[-1]
    lo = np.clip(np.arange(n) - half_width, 0, n)
    hi = np.clip(np.arange(n) + half_width + 1, 0, n)
    return csum[..., hi] - csum[..., lo]


class BandOpticalGainEstimator:
    """Tracks each band's per-mode optical gain from the per-band modal measurements.

    Parameters
    ----------
    wavelengths_nm : sequence of float
        Band centres, at least two.
    noise_variance_nm2 : numpy.ndarray
        (bands, modes) photon-noise variance of each band's modal estimate (nm^2);
        zeros when the loop is noiseless.
    time_constant_frames : float
        Time constant of the moving averages (frames).
    mode_pooling : int
        Neighbouring modes on each side whose statistics are pooled.
    warmup_frames : int, optional
        Frames before the first estimate (gains are 1 until then); default the time
        constant.
    """

    def __init__(
        self,
        wavelengths_nm: Sequence[float],
        noise_variance_nm2: np.ndarray,
        time_constant_frames: float = 200.0,
        mode_pooling: int = 5,
        warmup_frames: int | None = None,
    ) -> None:
        self.wavelengths_nm = np.asarray(wavelengths_nm, dtype=float)
        if self.wavelengths_nm.size < 2:
            raise ValueError("the optical-gain estimator needs at least two bands")
        if time_constant_frames < 1:
            raise ValueError(f"time_constant_frames must be >= 1 (got {time_constant_frames})")
        self.noise = np.asarray(noise_variance_nm2, dtype=float)
        self.ref = int(np.argmax(self.wavelengths_nm))
        self.alpha = 1.0 / float(time_constant_frames)
        self.mode_pooling = int(mode_pooling)
        self.warmup = int(time_constant_frames if warmup_frames is None else warmup_frames)
        n_bands, n_modes = self.noise.shape
        self.cross = np.zeros((n_bands, n_modes))
        self.frames_seen = 0
        self.kappa_nm2 = np.zeros(n_modes)
        self.gains = np.ones((n_bands, n_modes))

    def update(
        self, band_modes_nm: np.ndarray, command_step_nm: np.ndarray | None = None
    ) -> np.ndarray:
        """Take one frame of per-band modal estimates (bands, modes); return the gains.

        Parameters
        ----------
        band_modes_nm : numpy.ndarray
            (bands, modes) each band's own modal estimate this frame.
        command_step_nm : numpy.ndarray, optional
            (modes,) change of the DM commands applied this frame (``dm_steps``
            signal only; see :class:`DMStepGainEstimator`).
        """
        m = np.asarray(band_modes_nm, dtype=float)
        # cross[b] = <m_b m_ref>; cross[ref] = <m_ref^2>. Until 1/alpha frames are seen
        # a running mean (weight 1/n) avoids the start-up bias of an EMA from zero.
        product = self._product(m, command_step_nm)
        if product is None:
            return self.gains
        self.frames_seen += 1
        weight = max(self.alpha, 1.0 / self.frames_seen)
        self.cross += weight * (product - self.cross)
        if self.frames_seen >= self.warmup:
            self.kappa_nm2 = self._kappa()
            self.gains = gain_model(self.kappa_nm2, self.wavelengths_nm)
        return self.gains

    def _product(self, m: np.ndarray, command_step_nm: np.ndarray | None) -> np.ndarray | None:
        return m * m[self.ref]

    def _ratios(self) -> np.ndarray:
        cross = _pool(self.cross, self.mode_pooling)
        power = _pool(self.cross[self.ref] - self.noise[self.ref], self.mode_pooling)
        total = _pool(self.cross[self.ref], self.mode_pooling)
        # noise-corrected power, floored at a tenth of the raw power (noise-dominated
        # modes then give a ratio biased towards 1, i.e. no compensation)
        power = np.maximum(power, 0.1 * total)
        return np.where(power > 0, cross / np.where(power > 0, power, 1.0), 1.0)

    def _kappa(self) -> np.ndarray:
        return kappa_from_ratios(self._ratios(), self.wavelengths_nm, self.ref)


class DMStepGainEstimator(BandOpticalGainEstimator):
    """Band gain ratios from the response to the loop's own DM steps.

    In closed loop the residual is built from the bands' past measurements, so slowly
    varying, band-specific aliasing ``a_b`` is fed back: the bands' measurements
    decorrelate and the plain ratio reads low. The DM step ``dc`` applied at frame
    ``k`` changes every band's measurement by ``-g_b dc``, while aliasing and
    turbulence change little in one frame (1 cm of wind at 10 m/s and 1 kHz). So the
    frame-to-frame change ``dm_b = m_b[k] - m_b[k-1]`` correlated with ``dc`` gives

    ``<dm_b dc> = -g_b <dc^2> - loop_gain cov(n_b, n_loop)``

    where the last term (this band's noise at ``k-1`` is in the loop's estimate that made
    the step, delay 1) is predicted from the noise model and removed. The ratio to the
    reference band is ``g_b / g_ref``; the wavelength model then gives absolute gains.

    Parameters
    ----------
    step_noise_cov_nm2 : numpy.ndarray
        (bands, modes) ``loop_gain * cov(n_b, n_loop)`` per mode (zeros without noise).
    Other parameters as :class:`BandOpticalGainEstimator`.
    """

    def __init__(self, wavelengths_nm, step_noise_cov_nm2, **kwargs) -> None:
        cov = np.asarray(step_noise_cov_nm2, dtype=float)
        super().__init__(wavelengths_nm, np.zeros_like(cov), **kwargs)
        self.step_noise = cov
        self._previous: np.ndarray | None = None

    def _product(self, m: np.ndarray, command_step_nm: np.ndarray | None) -> np.ndarray | None:
        if command_step_nm is None:
            raise ValueError("the dm_steps optical-gain signal needs the DM command step")
        previous, self._previous = self._previous, m.copy()
        if previous is None:
            return None
        return (m - previous) * np.asarray(command_step_nm, dtype=float)[None, :]

    def _ratios(self) -> np.ndarray:
        response = _pool(self.cross + self.step_noise, self.mode_pooling)  # ~ -g <dc^2>
        ref = response[self.ref]
        ok = ref < 0
        return np.where(ok[None, :], response / np.where(ok, ref, -1.0)[None, :], 1.0)


def band_noise_variance_nm2(
    band_matrices: Sequence[np.ndarray], slope_variance: Sequence[np.ndarray]
) -> np.ndarray:
    """Photon-noise variance of each band's modal estimate, ``sum_j CM[i, j]^2 var_j``."""
    return np.stack(
        [
            (np.asarray(cm, dtype=float) ** 2) @ np.asarray(var, dtype=float)
            for cm, var in zip(band_matrices, slope_variance, strict=True)
        ]
    )
