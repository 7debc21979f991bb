"""The actuator mirror and the KL basis of its own space (dm.basis: actuator_kl)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from soapy_pwfs.optics.geometry import circular_pupil
from soapy_pwfs.physics.dm_actuators import (
    ActuatorDM,
    actuator_kl_basis,
    actuator_positions,
    canonical_degenerate_modes,
    default_actuators_across,
    influence_matrix,
    von_karman_covariance,
)

N_PX, DIAMETER, OBSTRUCTION, N_MODES = 96, 8.0, 0.14, 150


@pytest.fixture(scope="module")
def mirror():
    pupil = circular_pupil(N_PX, OBSTRUCTION)
    positions, pitch = actuator_positions(default_actuators_across(N_MODES), DIAMETER, OBSTRUCTION)
    influence = influence_matrix(pupil, DIAMETER, positions, pitch, 0.15)
    basis, variance = actuator_kl_basis(influence, positions, 25.0, N_MODES)
    return ActuatorDM(influence, basis, pupil), variance, pitch


def modes_on_pupil(dm):
    inside = dm.pupil > 0
    return np.stack([dm.mode(i)[inside] for i in range(dm.n_modes)])


def test_modes_are_orthonormal_piston_free_and_projected_back(mirror):
    dm, _, _ = mirror
    m = modes_on_pupil(dm)
    np.testing.assert_allclose(m @ m.T / m.shape[1], np.eye(dm.n_modes), atol=1e-5)
    assert np.abs(m.mean(axis=1)).max() < 1e-4
    c = np.random.default_rng(1).normal(0.0, 50.0, dm.n_modes)
    np.testing.assert_allclose(dm.project(dm.opd_nm(c)), c, atol=1e-3)
    batch = np.stack([dm.opd_nm(c), dm.opd_nm(2 * c)])
    np.testing.assert_allclose(dm.project(batch), np.stack([c, 2 * c]), atol=2e-3)


def test_the_first_modes_are_tip_tilt_then_second_order(mirror):
    """Tip and tilt first (equal variance, a rotated pair), then the three second-order
    Zernikes (focus and both astigmatisms) in the next three."""
    dm, variance, _ = mirror
    inside = dm.pupil > 0
    yy, xx = (np.mgrid[:N_PX, :N_PX] - N_PX / 2 + 0.5)[:, inside]
    m = modes_on_pupil(dm)

    def share(mode, shapes):  # fraction of the mode's power in span(shapes)
        q, _ = np.linalg.qr(np.stack(shapes, axis=1) - np.mean(shapes, axis=1))
        return float(np.sum((q.T @ mode) ** 2) / np.sum(mode**2))

    for i in (0, 1):
        assert share(m[i], [xx, yy]) > 0.95  # KL tip carries some coma (0.976 here)
    assert variance[0] == pytest.approx(variance[1], rel=1e-9)
    second = [xx**2 + yy**2, xx**2 - yy**2, xx * yy]
    for i in (2, 3, 4):
        assert share(m[i], second) > 0.9
    assert np.all(np.diff(variance) <= 1e-12 * variance[0])


def test_modes_decorrelate_von_karman_turbulence(mirror):
    """The basis diagonalises the covariance it was built from: commands of screens
    made with that covariance at the actuators are uncorrelated between modes."""
    dm, variance, _ = mirror
    positions, _ = actuator_positions(default_actuators_across(N_MODES), DIAMETER, OBSTRUCTION)
    cov = von_karman_covariance(
        np.hypot(*(positions[:, None, :] - positions[None, :, :]).transpose(2, 0, 1)), 25.0
    )
    gram_basis = dm.basis.astype(float)
    f = dm._influence.astype(float)  # the test reads the mirror's geometry
    n = f.shape[0]
    means = np.asarray(f.sum(axis=0)).ravel() / n
    g = (f.T @ f).toarray() / n - np.outer(means, means)
    modal = gram_basis.T @ g @ cov @ g @ gram_basis
    off = modal - np.diag(np.diag(modal))
    assert np.abs(off).max() < 1e-3 * modal[0, 0]
    np.testing.assert_allclose(np.diag(modal), variance, rtol=1e-3)


def test_the_mirror_fits_turbulence_as_an_actuator_grid_should(mirror):
    """Fitting error of the full basis: sigma^2 = a (pitch / r0)^5/3 rad^2 with a ~ 0.2-0.4
    for Gaussian influence functions (0.28 for a continuous-sheet DM)."""
    from aotools.turbulence.phasescreen import ft_phase_screen

    dm, _, pitch = mirror
    r0 = 0.6
    rng = np.random.default_rng(4)
    inside = dm.pupil > 0
    dx = DIAMETER / N_PX
    residual = []
    for _ in range(6):
        screen = ft_phase_screen(r0, 4 * N_PX, dx, 25.0, 0.01, seed=rng)[:N_PX, :N_PX]
        screen = screen - screen[inside].mean()
        fitted = screen - dm.opd_nm(dm.project(screen))
        residual.append(np.var(fitted[inside]))
    coefficient = np.mean(residual) / (pitch / r0) ** (5 / 3)
    assert 0.15 < coefficient < 0.5


def test_the_influence_functions_are_sparse_and_the_mirror_small(mirror):
    dm, _, _ = mirror
    per_px = dm._influence.nnz / dm._influence.shape[0]
    assert 10 < per_px < 30  # ~pi 2.5^2 actuators, whatever the telescope
    dense = dm.n_modes * int((dm.pupil > 0).sum()) * 4
    assert dm.nbytes < dense


def test_degenerate_modes_are_rotated_to_one_basis_whatever_the_solver_returned(mirror):
    dm, variance, _ = mirror
    basis = dm.basis.astype(float)[:, :4]
    angle = 0.7
    rot = np.eye(4)
    rot[:2, :2] = [[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]]
    rot[3, 3] = -1.0
    again = canonical_degenerate_modes(basis @ rot, variance[:4])
    np.testing.assert_allclose(again, canonical_degenerate_modes(basis, variance[:4]), atol=1e-6)


def test_von_karman_covariance_is_continuous_at_zero_and_decays():
    r = np.array([0.0, 1e-9, 1e-3, 1.0, 10.0, 100.0])
    c = von_karman_covariance(r, 25.0)
    assert c[0] == pytest.approx(c[1], rel=1e-6) and c[1] == pytest.approx(c[2], rel=1e-2)
    assert np.all(np.diff(c) < 0)
    # The structure function 2 (C(0) - C(r)) tends to Kolmogorov's 6.88 r^5/3 for r << L0.
    assert 2 * (c[0] - c[3]) == pytest.approx(6.88, rel=0.1)


def test_a_mirror_that_cannot_make_the_modes_is_refused_naming_the_key():
    from soapy_pwfs.assembly import config_from_dict, resolve
    from soapy_pwfs.errors import ConfigError
    from tests.helpers import small

    with pytest.raises(ConfigError, match=r"dm\.n_modes"):
        resolve(
            config_from_dict(
                small(dm={"n_modes": 40, "basis": "actuator_kl", "actuators_across": 6})
            )
        )
    with pytest.raises(ConfigError, match=r"dm\.actuators_across"):
        resolve(
            config_from_dict(
                small(dm={"n_modes": 40, "basis": "actuator_kl", "actuators_across": 40})
            )
        )


def test_the_actuator_mirror_closes_the_loop_as_the_kl_mirror_does():
    from soapy_pwfs.assembly import config_from_dict
    from soapy_pwfs.loop import Simulation
    from tests.helpers import small

    strehl = {
        basis: Simulation(config_from_dict(small(dm={"n_modes": 40, "basis": basis})))
        .run(seed=3)
        .long_exposure_strehl
        for basis in ("kl", "actuator_kl")
    }
    open_loop = (
        Simulation(config_from_dict(small(control={"gain": 0.0, "scheme": "single"})))
        .run(seed=3)
        .long_exposure_strehl
    )
    assert strehl["actuator_kl"] > 0.85 and open_loop < 0.5
    assert strehl["actuator_kl"] == pytest.approx(strehl["kl"], abs=0.03)


def test_info_names_the_actuator_mirror():
    from soapy_pwfs.assembly import load_plan
    from soapy_pwfs.interfaces.info import derived_quantities, info_lines

    plan = load_plan(Path(__file__).parents[1] / "conf" / "elt_xao_mkid.yaml")
    text = "\n".join(info_lines(plan, derived_quantities(plan), "elt_xao_mkid"))
    assert "500 KL modes of a 76-across actuator mirror" in text
