"""Error budget terms measured on the simulation's own atmosphere and DM."""

from __future__ import annotations

import math

import numpy as np


def measured_fitting_error_rad2(components, n_screens: int = 20, spacing_frames: int = 50) -> float:
    """Mean residual variance (rad^2 at the science wavelength) after the best fit of
    the DM modes to independent-ish atmosphere samples: the fitting error of this
    sampled model, the floor a perfect loop would reach.

    The atmosphere object is advanced; rebuild it before a run that needs frame 0.
    """
    atm, dm, science = components.atmosphere, components.dm, components.science
    inside = science.pupil > 0
    k = 2 * math.pi / science.wavelength_nm
    values = []
    for _ in range(n_screens):
        opd = atm.opd_nm()
        fit = opd - dm.opd_nm(dm.project(opd))
        values.append(np.var(fit[inside]) * k**2)
        for _ in range(spacing_frames):
            atm.step()
    return float(np.mean(values))
