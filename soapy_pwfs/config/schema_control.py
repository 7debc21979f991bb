"""The ``control`` section of the schema: reconstruction, modal gains, the integrator."""

from __future__ import annotations

from dataclasses import dataclass

from soapy_pwfs.config.fields import spec


@dataclass(frozen=True)
class ControlConfig:
    """Reconstruction and temporal control."""

    scheme: str | None = spec(
        "combined",
        "The paper's schemes, each a band reduction and a reconstructor: single "
        "(single + svd), summed (summed + svd), combined (separate + svd), weighted "
        "(separate + weighted) or mmse (separate + mmse). null: set by "
        "control.band_reduction and control.reconstructor (null when either is given "
        "without it).",
        "",
        choices=("single", "summed", "combined", "weighted", "mmse"),
    )
    band_reduction: str | None = spec(
        None,
        "How the detected bands reach the slopes: single (one band, control.band), "
        "summed (added before the slopes) or separate (each band its own slopes). "
        "null: from control.scheme; a value must agree with it.",
        "",
        registry="band_reduction",
    )
    reconstructor: str | None = spec(
        None,
        "Control matrix: svd (truncated least squares), weighted (least squares weighted "
        "by 1 / slope noise) or mmse (minimum variance, KL prior). null: from "
        "control.scheme; a value must agree with it.",
        "",
        registry="reconstructor",
    )
    band: int = spec(0, "Band index used by the single band reduction.", "", ge=0)
    gain: float = spec(0.6, "Integrator gain.", "", ge=0, lt=2)
    delay_frames: int = spec(1, "Frames from measurement to DM application.", "frames", ge=1)
    leak: float = spec(0.0, "Integrator leak.", "", ge=0, lt=1)
    svd_truncate_count: int = spec(
        0, "Zero this many smallest singular values (the paper: 42; see model choices).", "", ge=0
    )
    svd_rcond: float | None = spec(
        None, "Also zero singular values below rcond * s_max.", "", ge=0, lt=1
    )
    inverse: str = spec(
        "svd",
        "How the svd / weighted reconstructors invert: svd (numpy's SVD, the reference) "
        "or normal_equations (the eigen-decomposition of H^T W^2 H summed over blocks of "
        "rows: no second copy of the interaction matrix, for thousands of modes; relative "
        "error ~ condition number^2 x 1e-16).",
        "",
        choices=("svd", "normal_equations"),
        since=5,
    )
    pushpull_nm: float = spec(10.0, "Push-pull calibration amplitude per mode (RMS).", "nm", gt=0)
    optical_gain_compensation: str = spec(
        "none",
        "On-line optical gains from the bands (combined/weighted, >= 2 bands): none; "
        "estimate (track and record them); reconstructor (gain-compensated joint "
        "reconstructor); integrator (modal integrator gains / effective optical gain).",
        "",
        choices=("none", "estimate", "reconstructor", "integrator"),
    )
    optical_gain_signal: str = spec(
        "dm_steps",
        "What the on-line optical-gain estimate correlates: band_ratio (the bands' "
        "measurements of the residual) or dm_steps (each band's response to the loop's "
        "own DM steps; immune to fed-back aliasing).",
        "",
        choices=("band_ratio", "dm_steps"),
    )
    optical_gain_time_constant_frames: float = spec(
        200.0, "Time constant of the on-line optical-gain estimate.", "frames", ge=1
    )
    optical_gain_mode_pooling: int = spec(
        5, "Neighbouring KL modes on each side pooled by the optical-gain estimate.", "", ge=0
    )
    modal_gains: str = spec(
        "fixed",
        "Integrator gains: fixed (control.gain for every mode) or optimized (per mode, "
        "minimising the residual variance from pseudo-open-loop telemetry; control.gain "
        "during the bootstrap).",
        "",
        choices=("fixed", "optimized"),
        since=2,
    )
    gain_bootstrap_frames: int = spec(
        200,
        "optimized gains: frames at control.gain before the first update.",
        "frames",
        ge=64,
        since=2,
    )
    gain_update_frames: int = spec(
        400,
        "optimized gains: frames between updates (each reads the last this many frames).",
        "frames",
        ge=32,
        since=2,
    )
    gain_mode_pooling: int = spec(
        5,
        "optimized gains: neighbouring KL modes on each side whose temporal spectra are "
        "averaged (less estimation noise on short windows).",
        "",
        ge=0,
        since=2,
    )
    gain_modulus_margin: float = spec(
        0.5,
        "optimized gains: smallest distance of the Nyquist locus to -1 every mode keeps "
        "(0.5: disturbance amplification <= 2, gain margin >= 2, phase margin >= 29 deg).",
        "",
        gt=0,
        lt=1,
        since=2,
    )
    optical_gain_probe: str = spec(
        "ideal",
        "optimized gains without on-line compensation: where the optical gains come "
        "from. ideal: a noiseless push-pull around the loop's true residual (an upper "
        "bound: no telescope has it); dither: small sinusoids on a few KL modes added to "
        "the DM commands and demodulated from the loop's own measurements (a telescope "
        "can run it; its residual is in the Strehl); none: OG = 1 (no knowledge).",
        "",
        choices=("ideal", "dither", "none"),
        since=4,
    )
    optical_gain_dither_nm: float = spec(
        5.0,
        "dither probe: peak amplitude of each probed mode's sinusoid (8 modes, log-spaced; "
        "residual cost 8 a^2 / 2).",
        "nm",
        gt=0,
        le=200,
        since=4,
    )
