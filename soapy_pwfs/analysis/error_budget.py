"""Error budget of a closed-loop run from its telemetry (nm RMS per term).

One mode of the loop (:mod:`soapy_pwfs.control.loop_transfer`): the residual is

    r = E phi - (H / OG) e,     e = m - OG r  (the measurement error)

with ``phi`` the in-band turbulence, ``m`` the modal estimate and ``e`` everything the
estimate carries besides ``OG r``: photon noise, aliasing (the out-of-band residual
seen by the sensor), and the departure of the sensor from a fixed gain (optical-gain
error, non-linearity). The run's variance is that of the controlled modes (KL modes
are orthonormal in nm RMS over the pupil, :mod:`soapy_pwfs.physics.dm`, so their squared
coefficients add up to the variance they carry) plus what lies outside them.

Terms (variances summed over modes, reported as square roots):

- ``fitting``: per frame ``residual_rms^2 - sum_i r_i^2`` (exact for the orthonormal
  basis), averaged over the analysed frames;
- ``servo``: ``sum_k w_k |E(G, f_k)|^2 S_phi(f_k)`` with ``phi = r + a`` (true modes plus
  the applied commands: the in-band turbulence itself, no noise to subtract), from the
  prewhitened PSD (:mod:`soapy_pwfs.control.temporal_psd`), or from the POL minus the
  noise floor (``servo_from="pseudo_open_loop"``, what a real system can do);
- ``noise``: ``v / OG^2 * sum_k h_k^2`` per mode, ``v`` the model's noise variance of the
  estimate when given (the detector's photon noise through the reconstructor),
  otherwise the white plateau of ``e``'s PSD;
- ``aliasing``: the given per-frame modal aliasing sequence (the reconstruction of the
  residual's out-of-band part, noiseless) propagated with ``|H|^2 / OG^2``; without it,
  the fallback is the measurement error ``e`` minus the white noise, propagated alike,
  which then also holds the optical-gain term;
- ``optical_gain``: with an aliasing sequence, what of ``e`` is neither noise nor
  aliasing (optical-gain error and non-linearity), propagated alike; None otherwise;
- ``total_estimated``: the quadratic sum; ``measured``: the mean residual RMS;
  ``measured_quadratic``: ``sqrt(mean(rms^2))``, the quantity the terms add up to.

Neglected: cross terms between the terms (aliasing is correlated with the in-band
turbulence under frozen flow; non-linearity with the residual). ``in_band_measured``
(``sqrt(mean sum r^2)``) against the in-band terms shows their size.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from soapy_pwfs.control.loop_transfer import closed_loop, noise_gain, rejection
from soapy_pwfs.control.modal_gains import servo_weights
from soapy_pwfs.control.pseudo_open_loop import pseudo_open_loop, rebuild_commands
from soapy_pwfs.control.temporal_psd import (
    DEFAULT_PLATEAU_FROM,
    DEFAULT_SEGMENT_FRAMES,
    ModalSpectra,
    modal_spectra,
    quadrature_weights,
    segment_length,
    welch_psd,
)

TERMS = ("fitting", "servo", "noise", "aliasing", "optical_gain")


@dataclass(frozen=True)
class ErrorBudget:
    """Error terms of a run, nm RMS (module docstring); None where not separable."""

    fitting: float
    servo: float
    noise: float
    aliasing: float | None
    optical_gain: float | None
    total_estimated: float
    measured: float
    measured_quadratic: float
    in_band_measured: float
    frames: tuple[int, int]
    methods: dict[str, str] = field(default_factory=dict)

    def as_dict(self) -> dict:
        """For summary.json (``error_budget_nm``): plain floats, None, the methods."""
        out = asdict(self)
        out["frames"] = list(self.frames)
        return out


def fitting_variance_nm2(residual_rms_nm: np.ndarray, true_modes_nm: np.ndarray) -> np.ndarray:
    """(frames,) variance outside the controlled modes: ``rms^2 - sum_i r_i^2``, nm^2."""
    r = np.asarray(true_modes_nm, dtype=float)
    return np.asarray(residual_rms_nm, dtype=float) ** 2 - np.sum(r * r, axis=1)


def servo_variance_nm2(
    spectra: ModalSpectra,
    effective_gains: np.ndarray,
    delay_frames: int = 1,
    leak: float = 0.0,
    noise_density: np.ndarray | None = None,
) -> np.ndarray:
    """(modes,) ``integral |E|^2 S_turb`` from prewhitened spectra, nm^2.

    ``noise_density`` (nm^2/Hz, one-sided) is the white part to remove first (POL
    spectra); None for spectra of the turbulence itself.
    """
    g = np.broadcast_to(np.asarray(effective_gains, dtype=float), spectra.low_power.shape)
    zi = np.exp(-2j * np.pi * spectra.freqs_hz / spectra.frame_rate_hz)
    s = spectra.difference_psd
    if noise_density is not None:
        s = s - noise_density[:, None] * spectra.white_response
    w = servo_weights(zi, g[:, None], delay_frames, leak, spectra.leak)
    out = np.einsum("mk,k,mk->m", w, spectra.weights_hz, s)
    return out


def propagated_variance_nm2(
    error_nm: np.ndarray,
    effective_gains: np.ndarray,
    optical_gains: float | np.ndarray,
    frame_rate_hz: float,
    delay_frames: int = 1,
    leak: float = 0.0,
    segment_frames: int = DEFAULT_SEGMENT_FRAMES,
    white_density: np.ndarray | None = None,
) -> np.ndarray:
    """(modes,) residual variance of a measurement-error sequence (frames, modes):
    ``integral |H|^2 / OG^2 (S_e - white) df`` (``white``: a one-sided density to leave
    out, e.g. the photon noise), nm^2."""
    freqs, psd = welch_psd(error_nm, frame_rate_hz, segment_frames)
    if white_density is not None:
        psd = psd - np.asarray(white_density)[:, None]
    g = np.asarray(effective_gains, dtype=float)
    h2 = (
        np.abs(
            closed_loop(
                freqs[None, :],
                g[:, None],
                frame_rate_hz=frame_rate_hz,
                delay_frames=delay_frames,
                leak=leak,
            )
        )
        ** 2
    )
    weights = quadrature_weights(2 * (len(freqs) - 1), frame_rate_hz)
    og = np.broadcast_to(np.asarray(optical_gains, dtype=float), g.shape)
    return (h2 * psd) @ weights / (og * og)


def white_variance_nm2(
    sequences_nm: np.ndarray,
    frame_rate_hz: float,
    segment_frames: int = DEFAULT_SEGMENT_FRAMES,
    plateau_from: float = DEFAULT_PLATEAU_FROM,
) -> np.ndarray:
    """(modes,) variance of the white part of sequences, read on their PSD's plateau
    above ``plateau_from`` of Nyquist (``density * f_s / 2``), nm^2."""
    freqs, psd = welch_psd(sequences_nm, frame_rate_hz, segment_frames)
    band = freqs >= plateau_from * 0.5 * frame_rate_hz
    return np.mean(psd[:, band], axis=1) * 0.5 * frame_rate_hz


def _constant_gains(gains: np.ndarray, frames: slice, n_frames: int, n_modes: int):
    g = np.asarray(gains, dtype=float)
    if g.ndim < 2:
        return np.broadcast_to(g, (n_modes,)).copy()
    used = g[frames]
    if not np.all(used == used[0]):
        raise ValueError(
            "the gains change inside the analysed frames: analyse the frames after the "
            "last gain update (burn_in_frames) or each constant stretch apart"
        )
    return used[0].copy()


def error_budget(
    residual_rms_nm: np.ndarray,
    true_modes_nm: np.ndarray,
    measured_modes_nm: np.ndarray,
    gains: float | np.ndarray,
    *,
    frame_rate_hz: float,
    optical_gains: float | np.ndarray = 1.0,
    delay_frames: int = 1,
    leak: float = 0.0,
    burn_in_frames: int = 0,
    applied_commands_nm: np.ndarray | None = None,
    noise_variance_nm2: float | np.ndarray | None = None,
    aliasing_modes_nm: np.ndarray | None = None,
    servo_from: str = "turbulence",
    segment_frames: int = DEFAULT_SEGMENT_FRAMES,
) -> ErrorBudget:
    """The error budget of a run (module docstring).

    Parameters
    ----------
    residual_rms_nm : numpy.ndarray
        (frames,) residual RMS over the pupil (``LoopResult.residual_rms_nm``).
    true_modes_nm : numpy.ndarray
        (frames, modes) modal projection of the residual (``true_modes_nm``).
    measured_modes_nm : numpy.ndarray
        (frames, modes) modal estimates (``measured_modes_nm``).
    gains : float or numpy.ndarray
        Integrator gain per mode (``gain * modal_gain``), or (frames, modes) the gain of
        each frame's step (constant over the analysed frames).
    frame_rate_hz : float
        Loop rate.
    optical_gains : float or numpy.ndarray
        OG of the modal estimate per mode.
    delay_frames, leak :
        The integrator's.
    burn_in_frames : int
        Frames left out at the start.
    applied_commands_nm : numpy.ndarray, optional
        (frames, modes) commands applied at each frame; rebuilt from the measurements
        and the gains when absent (:func:`~soapy_pwfs.control.pseudo_open_loop.rebuild_commands`).
    noise_variance_nm2 : float or numpy.ndarray, optional
        Model noise variance of the estimate per mode (nm^2).
    aliasing_modes_nm : numpy.ndarray, optional
        (frames, modes) modal aliasing sequence (noiseless reconstruction of the
        residual's out-of-band part).
    servo_from : str
        ``turbulence`` (``r + a``) or ``pseudo_open_loop`` (``m / OG + a`` minus noise).
    segment_frames : int
        Welch segment.
    """
    if servo_from not in ("turbulence", "pseudo_open_loop"):
        raise ValueError(f"servo_from must be turbulence or pseudo_open_loop (got {servo_from!r})")
    rms = np.asarray(residual_rms_nm, dtype=float)
    r = np.asarray(true_modes_nm, dtype=float)
    m = np.asarray(measured_modes_nm, dtype=float)
    n_frames, n_modes = r.shape
    frames = slice(int(burn_in_frames), n_frames)
    analysed = n_frames - int(burn_in_frames)
    segment_length(analysed - 1, segment_frames)  # enough frames (raises otherwise)
    og = np.broadcast_to(np.asarray(optical_gains, dtype=float), (n_modes,)).copy()
    g = _constant_gains(gains, frames, n_frames, n_modes)
    effective = g * og
    commands = (
        rebuild_commands(m, gains, delay_frames, leak)
        if applied_commands_nm is None
        else np.asarray(applied_commands_nm, dtype=float)
    )
    methods = {}

    fitting2 = float(np.mean(fitting_variance_nm2(rms[frames], r[frames])))
    in_band2 = float(np.mean(np.sum(r[frames] ** 2, axis=1)))
    methods["fitting"] = "mean over frames of residual_rms^2 - sum(true_modes^2)"

    error = m[frames] - og * r[frames]  # noise + aliasing + optical-gain error
    if noise_variance_nm2 is not None:
        white = np.broadcast_to(np.asarray(noise_variance_nm2, dtype=float), (n_modes,))
        methods["noise"] = "model noise variance / OG^2 x noise gain of the loop"
    else:
        white = white_variance_nm2(error, frame_rate_hz, segment_frames)
        methods["noise"] = (
            "white plateau of the measurement error m - OG r (upper half of the band) "
            "/ OG^2 x noise gain"
        )
    noise2_modes = white / og**2 * noise_gain(effective, delay_frames, leak)
    white_density = 2.0 * white / frame_rate_hz

    if servo_from == "turbulence":
        spectra = modal_spectra(r[frames] + commands[frames], frame_rate_hz, segment_frames, leak)
        servo2_modes = servo_variance_nm2(spectra, effective, delay_frames, leak)
        methods["servo"] = "|E|^2 x prewhitened PSD of the in-band turbulence r + a"
    else:
        pol = pseudo_open_loop(m[frames], commands[frames], og)
        spectra = modal_spectra(pol, frame_rate_hz, segment_frames, leak)
        servo2_modes = servo_variance_nm2(
            spectra, effective, delay_frames, leak, white_density / og**2
        )
        methods["servo"] = "|E|^2 x (prewhitened POL PSD - white noise floor)"

    def propagate(sequence, leave_out=None):
        return propagated_variance_nm2(
            sequence,
            effective,
            og,
            frame_rate_hz,
            delay_frames,
            leak,
            segment_frames,
            leave_out,
        )

    measurement2 = float(np.sum(propagate(error, white_density)))
    if aliasing_modes_nm is not None:
        alias = np.asarray(aliasing_modes_nm, dtype=float)[frames]
        aliasing2 = float(np.sum(propagate(alias)))
        optical_gain2: float | None = max(measurement2 - aliasing2, 0.0)
        methods["aliasing"] = "given modal aliasing sequence x |H|^2 / OG^2"
        methods["optical_gain"] = (
            "measurement error m - OG r less its white noise and the aliasing, x |H|^2 / OG^2"
        )
    else:
        aliasing2 = max(measurement2, 0.0)
        optical_gain2 = None
        methods["aliasing"] = (
            "fallback: measurement error m - OG r less its white noise, x |H|^2 / OG^2 "
            "(holds the optical-gain error and non-linearity too)"
        )
        methods["optical_gain"] = "not separable without the aliasing sequence"

    servo2 = max(float(np.sum(servo2_modes)), 0.0)
    noise2 = float(np.sum(noise2_modes))
    parts = [fitting2, servo2, noise2, aliasing2] + (
        [optical_gain2] if optical_gain2 is not None else []
    )
    return ErrorBudget(
        fitting=math.sqrt(max(fitting2, 0.0)),
        servo=math.sqrt(servo2),
        noise=math.sqrt(noise2),
        aliasing=math.sqrt(aliasing2),
        optical_gain=None if optical_gain2 is None else math.sqrt(optical_gain2),
        total_estimated=math.sqrt(sum(max(p, 0.0) for p in parts)),
        measured=float(np.mean(rms[frames])),
        measured_quadratic=float(np.sqrt(np.mean(rms[frames] ** 2))),
        in_band_measured=math.sqrt(in_band2),
        frames=(int(burn_in_frames), int(n_frames)),
        methods=methods,
    )


def spectra_for_figure(
    true_modes_nm: np.ndarray,
    measured_modes_nm: np.ndarray,
    applied_commands_nm: np.ndarray,
    gains: np.ndarray,
    *,
    frame_rate_hz: float,
    optical_gains: float | np.ndarray = 1.0,
    delay_frames: int = 1,
    leak: float = 0.0,
    burn_in_frames: int = 0,
    n_shown: int = 4,
    segment_frames: int = DEFAULT_SEGMENT_FRAMES,
) -> dict[str, np.ndarray]:
    """Arrays for :func:`~soapy_pwfs.analysis.budget_figures.plot_temporal_spectra`:
    POL and residual PSDs of ``n_shown`` modes spread over the KL range (log-spaced
    indices), the rejection ``|E|^2`` at each one's effective gain.

    Returns
    -------
    dict
        ``freqs_hz`` (n_f,), ``modes`` (n_shown,), ``pol_psd``, ``residual_psd``,
        ``rejection_sq`` (n_shown, n_f), ``noise_density`` (n_shown,) nm^2/Hz.
    """
    r = np.asarray(true_modes_nm, dtype=float)
    n_modes = r.shape[1]
    modes = np.unique(np.round(np.geomspace(1, n_modes, n_shown)).astype(int) - 1)
    frames = slice(int(burn_in_frames), r.shape[0])
    og = np.broadcast_to(np.asarray(optical_gains, dtype=float), (n_modes,))[modes]
    g = np.broadcast_to(np.asarray(gains, dtype=float), (n_modes,))[modes]
    pol = pseudo_open_loop(
        np.asarray(measured_modes_nm, float)[frames][:, modes],
        np.asarray(applied_commands_nm, float)[frames][:, modes],
        og,
    )
    spectra = modal_spectra(pol, frame_rate_hz, segment_frames)
    _, residual_psd = welch_psd(r[frames][:, modes], frame_rate_hz, spectra.segment_frames)

    e2 = (
        np.abs(
            rejection(
                spectra.freqs_hz[None, :],
                (g * og)[:, None],
                frame_rate_hz=frame_rate_hz,
                delay_frames=delay_frames,
                leak=leak,
            )
        )
        ** 2
    )
    return {
        "freqs_hz": spectra.freqs_hz,
        "modes": modes,
        "pol_psd": spectra.psd(),
        "residual_psd": residual_psd,
        "rejection_sq": e2,
        "noise_density": spectra.plateau(),
    }
