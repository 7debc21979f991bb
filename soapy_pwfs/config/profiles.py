"""Named numerical profiles, and the rule for a burn-in that a shorter run changes.

Profiles are values a profile gives the keys a configuration leaves unset.

``numerics.profile: accuracy`` is the converged discretisation of the convergence
study (docs/convergence.md, ``benchmarks/convergence.py``); ``default`` changes nothing
and keeps the fast shipped numerics. Phase sampling (``wfs.oversampling``) is not part
of a profile: it is set by the physics of r0 (the sampling rule, docs/model_choices.md).
"""

from __future__ import annotations

#: profile -> {dotted key: value used when the configuration does not set the key}
NUMERICS_PROFILES: dict[str, dict[str, object]] = {
    "default": {},
    "accuracy": {
        "wfs.focal_sampling": 4.4,
        "wfs.modulation_spacing_lambda_over_d": 0.25,
    },
}


def shortened_burn_in(frames: int) -> int:
    """Burn-in of a run cut to ``frames`` frames when the configuration's burn-in no
    longer fits: a fifth of the frames (the ``--frames`` of ``run``, sweeps, benchmarks)."""
    return int(frames) // 5
