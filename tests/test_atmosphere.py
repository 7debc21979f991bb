"""Tests of soapy_pwfs.physics.atmosphere: r0 scaling, von Karman statistics, frozen flow, seeds."""

from __future__ import annotations

import math

import numpy as np
import pytest
from aotools.turbulence.infinitephasescreen import PhaseScreenVonKarman
from aotools.turbulence.slopecovariance import structure_function_vk

from soapy_pwfs.physics.atmosphere import Atmosphere, Layer, r0_at_wavelength

FRAME_TIME_S = 1e-3
PIXEL_SCALE_M = 0.1


def _phase_rad(opd_nm: np.ndarray) -> np.ndarray:
    """OPD (nm) -> phase (rad) at 500 nm, the wavelength r0 refers to."""
    return opd_nm * 2.0 * np.pi / 500.0


def _structure_function(phase: np.ndarray, sep_px: int) -> float:
    """Mean of x and y phase structure functions at ``sep_px`` (rad^2)."""
    dx = phase[:, sep_px:] - phase[:, :-sep_px]
    dy = phase[sep_px:, :] - phase[:-sep_px, :]
    return 0.5 * (float(np.mean(dx**2)) + float(np.mean(dy**2)))


def _one_layer(
    speed_px: float,
    direction_deg: float,
    seed: int,
    n: int = 32,
    r0: float = 0.12,
    order: int = 1,
) -> Atmosphere:
    """Single-layer atmosphere that moves ``speed_px`` px per frame."""
    speed = speed_px * PIXEL_SCALE_M / FRAME_TIME_S
    return Atmosphere(
        n,
        PIXEL_SCALE_M,
        r0,
        25.0,
        [Layer(1.0, speed, direction_deg)],
        FRAME_TIME_S,
        np.random.default_rng(seed),
        interpolation_order=order,
    )


# --- r0(lambda) -----------------------------------------------------------------------


def test_r0_follows_six_fifths_law() -> None:
    # The paper's table gives r0 = 0.33 m at 1700 nm for 0.12 m at 500 nm; that
    # disagrees with the 6/5 law (0.521 m), which is what we implement and test.
    for wl, rounded in ((1700.0, 0.521), (1650.0, 0.503)):
        expected = 0.12 * (wl / 500.0) ** (6.0 / 5.0)
        got = r0_at_wavelength(0.12, wl)
        assert got == pytest.approx(expected, rel=1e-12)
        assert got == pytest.approx(rounded, abs=1e-3)
    assert r0_at_wavelength(0.12, 500.0) == pytest.approx(0.12, rel=1e-12)
    atm = _one_layer(0.0, 0.0, seed=0, n=8)
    assert atm.r0_m(1700.0) == pytest.approx(r0_at_wavelength(0.12, 1700.0), rel=1e-12)
    assert atm.r0_m() == pytest.approx(0.12, rel=1e-12)


# --- phase statistics -----------------------------------------------------------------


def test_structure_function_matches_von_karman() -> None:
    # 8 independent seeds x 4 frames; each frame moves more than a whole screen width,
    # so every sample is a window of fresh screen. Paper-like sampling: 0.1 m px,
    # r0 = 0.12 m, L0 = 25 m.
    n, r0, L0 = 64, 0.12, 25.0
    seps = np.array([1, 2, 4, 8])
    acc = np.zeros(seps.size)
    n_samples = 0
    for seed in range(8):
        # 100 px per frame > the 96 px aotools screen behind a 64 px window.
        speed = 100 * PIXEL_SCALE_M / FRAME_TIME_S
        atm = Atmosphere(
            n,
            PIXEL_SCALE_M,
            r0,
            L0,
            [Layer(1.0, speed, 0.0)],
            FRAME_TIME_S,
            np.random.default_rng(seed),
            interpolation_order=1,
        )
        for _ in range(4):
            phase = _phase_rad(atm.next_opd_nm())
            acc += [_structure_function(phase, int(s)) for s in seps]
            n_samples += 1
    measured = acc / n_samples
    theory = structure_function_vk(seps * PIXEL_SCALE_M, r0, L0)
    # Measured within 3 %. Tolerance 15 %: ensemble scatter (~5 % at 8 px) plus the
    # 2-column infinite-screen approximation, which biases the largest separations by
    # +-5-9 % depending on screen width. A 7 % error in r0 would already fail.
    np.testing.assert_allclose(measured / theory, 1.0, atol=0.15)


def test_variance_scales_as_r0_to_minus_five_thirds() -> None:
    # Same seed: the aotools screen is linear in r0^(-5/6), so the ratio is exact.
    a = _one_layer(0.7, 30.0, seed=5, r0=0.1)
    b = _one_layer(0.7, 30.0, seed=5, r0=0.2)
    for _ in range(3):
        oa, ob = a.next_opd_nm(), b.next_opd_nm()
        assert np.var(oa) / np.var(ob) == pytest.approx(2.0 ** (5.0 / 3.0), rel=1e-6)
        np.testing.assert_allclose(oa, 2.0 ** (5.0 / 6.0) * ob, atol=1e-6 * np.std(oa))


def test_frame_zero_is_the_burnt_in_aotools_screen_in_nm() -> None:
    # Black-box reference: aotools' own screen with the layer's child generator and
    # r0, scrolled by a screen width (burn-in), centre-cropped, rad at 500 nm -> nm.
    n, r0, L0, seed = 32, 0.12, 25.0, 9
    atm = Atmosphere(
        n,
        PIXEL_SCALE_M,
        r0,
        L0,
        [Layer(1.0, 0.0, 90.0)],
        FRAME_TIME_S,
        np.random.default_rng(seed),
        interpolation_order=1,
    )
    size = atm.screen_size
    assert size == 50  # ceil(32 sqrt 2) + 4 = 50, already of the parity of 32
    child = np.random.default_rng(seed).spawn(1)[0]
    ref = PhaseScreenVonKarman(size, PIXEL_SCALE_M, r0, L0, random_seed=child)
    for _ in range(size):
        ref.add_row()
    lo = (size - n) // 2
    expected = ref.scrn[lo : lo + n, lo : lo + n] * 500.0 / (2.0 * np.pi)
    np.testing.assert_allclose(atm.opd_nm(), expected, rtol=0, atol=1e-6 * np.std(expected))


# --- frozen flow ----------------------------------------------------------------------


@pytest.mark.parametrize("order", [1, 3])
@pytest.mark.parametrize(
    ("direction_deg", "dy", "dx"),
    [(0.0, 0, 1), (90.0, 1, 0), (180.0, 0, -1), (270.0, -1, 0), (-90.0, -1, 0)],
)
def test_one_pixel_per_frame_shifts_along_direction(
    direction_deg: float, dy: int, dx: int, order: int
) -> None:
    atm = _one_layer(1.0, direction_deg, seed=1, order=order)
    n = atm.n_pixels
    prev = atm.opd_nm()
    for _ in range(3):
        cur = atm.next_opd_nm()
        # cur[y + dy, x + dx] == prev[y, x] on the overlap.
        ys, yd = slice(max(0, -dy), n - max(0, dy)), slice(max(0, dy), n - max(0, -dy))
        xs, xd = slice(max(0, -dx), n - max(0, dx)), slice(max(0, dx), n - max(0, -dx))
        np.testing.assert_allclose(cur[yd, xd], prev[ys, xs], rtol=0, atol=1e-10)
        # The frame did change (not a frozen screen).
        assert np.max(np.abs(cur - prev)) > 0.1 * np.std(prev)
        prev = cur


def test_oblique_direction_moves_by_integer_vector() -> None:
    # Direction atan2(1, 2) at sqrt(5) px/frame moves (dy, dx) = (1, 2) px per frame;
    # both frames are bilinear samples of the same screen at the same points.
    direction = math.degrees(math.atan2(1.0, 2.0))
    atm = _one_layer(math.sqrt(5.0), direction, seed=2)
    o0 = atm.opd_nm()
    o1 = atm.next_opd_nm()
    np.testing.assert_allclose(o1[1:, 2:], o0[:-1, :-2], rtol=0, atol=1e-9)
    # The wrong way round (x and y swapped) must not match.
    assert np.max(np.abs(o1[2:, 1:] - o0[:-2, :-1])) > 0.1 * np.std(o0)
    # Cubic spline: the same up to the prefilter's boundary error (~3e-6 of the rms).
    cubic = _one_layer(math.sqrt(5.0), direction, seed=2, order=3)
    c0 = cubic.opd_nm()
    c1 = cubic.next_opd_nm()
    np.testing.assert_allclose(c1[1:, 2:], c0[:-1, :-2], rtol=0, atol=1e-4 * np.std(c0))


def test_oblique_interpolation_smoothing_is_as_documented() -> None:
    # A 45 deg wind reads the screen between pixels: bilinear smooths the pixel scale
    # (D(1 px) ~20 % low), the cubic spline much less; by 4 px both are unbiased.
    theory = structure_function_vk(np.array([1.0, 4.0]) * PIXEL_SCALE_M, 0.12, 25.0)
    ratios = {}
    for order in (1, 3):
        acc = np.zeros(2)
        for seed in range(4):
            atm = _one_layer(100.0, 45.0, seed=seed, order=order)
            for _ in range(6):
                phase = _phase_rad(atm.next_opd_nm())
                acc += [_structure_function(phase, 1), _structure_function(phase, 4)]
        ratios[order] = acc / 24 / theory
    assert 0.65 < ratios[1][0] < 0.9
    assert ratios[3][0] == pytest.approx(1.0, abs=0.12)
    assert ratios[3][0] > ratios[1][0] + 0.08
    np.testing.assert_allclose([ratios[1][1], ratios[3][1]], 1.0, atol=0.15)


def test_sub_pixel_shift_moves_by_the_right_fraction() -> None:
    half = _one_layer(0.5, 0.0, seed=3)
    o0 = half.opd_nm()
    o1 = half.next_opd_nm()
    # Half a pixel towards +x: the bilinear value half way between x-1 and x.
    np.testing.assert_allclose(o1[:, 1:], 0.5 * (o0[:, 1:] + o0[:, :-1]), rtol=0, atol=1e-10)
    o2 = half.next_opd_nm()
    np.testing.assert_allclose(o2[:, 1:], o0[:, :-1], rtol=0, atol=1e-10)

    # 0.3 px/frame for 10 frames = 3 px; 0.25 px/frame for 4 frames = 1 px/frame for 1.
    slow = _one_layer(0.3, 90.0, seed=3)
    s0 = slow.opd_nm()
    for _ in range(10):
        s10 = slow.next_opd_nm()
    np.testing.assert_allclose(s10[3:, :], s0[:-3, :], rtol=0, atol=1e-10)
    quarter, whole = _one_layer(0.25, 0.0, seed=4), _one_layer(1.0, 0.0, seed=4)
    for _ in range(4):
        q = quarter.next_opd_nm()
    np.testing.assert_allclose(q, whole.next_opd_nm(), rtol=0, atol=1e-10)


# --- seeds ----------------------------------------------------------------------------


def test_same_seed_same_sequence_different_seed_differs() -> None:
    layers = [Layer(0.6, 8.0, 10.0), Layer(0.4, 15.0, 200.0)]

    def sequence(seed: int) -> list[np.ndarray]:
        atm = Atmosphere(
            24,
            PIXEL_SCALE_M,
            0.12,
            25.0,
            layers,
            FRAME_TIME_S,
            np.random.default_rng(seed),
            interpolation_order=1,
        )
        return [atm.opd_nm()] + [atm.next_opd_nm() for _ in range(4)]

    a, b, c = sequence(11), sequence(11), sequence(12)
    for fa, fb, fc in zip(a, b, c, strict=True):
        np.testing.assert_array_equal(fa, fb)
        assert np.max(np.abs(fa - fc)) > 0.1 * np.std(fa)


# --- layers ---------------------------------------------------------------------------


def test_layers_split_r0_and_add_independently() -> None:
    n, r0, L0 = 32, 0.12, 25.0
    fractions = (0.5, 0.3, 0.2)
    var_total, var_sum, d1_total = 0.0, 0.0, 0.0
    d1_layers = np.zeros(len(fractions))
    n_samples = 0
    for seed in range(6):
        # Fresh window every frame (60 px > the 50 px screen), as in the statistics test.
        speed = 60 * PIXEL_SCALE_M / FRAME_TIME_S
        # Axis-aligned whole-pixel moves: exact read-out, so no interpolation smoothing.
        layers = [Layer(f, speed, d) for f, d in zip(fractions, (0.0, 90.0, 180.0), strict=True)]
        atm = Atmosphere(
            n,
            PIXEL_SCALE_M,
            r0,
            L0,
            layers,
            FRAME_TIME_S,
            np.random.default_rng(seed),
            interpolation_order=1,
        )
        for _ in range(6):
            atm.step()
            per_layer = atm.layer_opds_nm()
            total = atm.opd_nm()
            np.testing.assert_allclose(per_layer.sum(axis=0), total, rtol=0, atol=1e-9)
            var_total += float(np.var(total))
            var_sum += float(np.sum(np.var(per_layer, axis=(1, 2))))
            d1_total += _structure_function(_phase_rad(total), 1)
            d1_layers += [_structure_function(_phase_rad(p), 1) for p in per_layer]
            n_samples += 1
    assert atm.layer_r0_500nm_m == pytest.approx([r0 * f ** (-0.6) for f in fractions])
    # Independent layers: variances add. The window variance is carried by L0-scale
    # modes, so 36 windows scatter by ~+-20 %; the 1 px structure function, carried by
    # many small cells, adds up to a few per cent.
    assert var_total / var_sum == pytest.approx(1.0, abs=0.35)
    assert d1_total / d1_layers.sum() == pytest.approx(1.0, abs=0.08)
    # Each layer has the von Karman statistics of its own r0 = r0 f^(-3/5), and the
    # layers together those of r0.
    d1_theory = np.array(
        [structure_function_vk(PIXEL_SCALE_M, r0 * f ** (-0.6), L0) for f in fractions]
    )
    np.testing.assert_allclose(d1_layers / n_samples / d1_theory, 1.0, atol=0.1)
    d1_full = structure_function_vk(PIXEL_SCALE_M, r0, L0)
    assert d1_total / n_samples / d1_full == pytest.approx(1.0, abs=0.1)


def test_layers_with_identical_wind_are_different_screens() -> None:
    # One child generator per layer: two layers with the same wind must not coincide.
    layers = [Layer(0.5, 10.0, 0.0), Layer(0.5, 10.0, 0.0)]
    atm = Atmosphere(
        16,
        PIXEL_SCALE_M,
        0.12,
        25.0,
        layers,
        FRAME_TIME_S,
        np.random.default_rng(0),
        interpolation_order=1,
    )
    first, second = atm.layer_opds_nm()
    assert np.max(np.abs(first - second)) > 0.5 * np.std(first)


# --- validation -----------------------------------------------------------------------


def _kwargs(**changes: object) -> dict[str, object]:
    base: dict[str, object] = {
        "n_pixels": 16,
        "pixel_scale_m": 0.1,
        "r0_500nm_m": 0.12,
        "L0_m": 25.0,
        "layers": [Layer(1.0, 10.0, 0.0)],
        "frame_time_s": 1e-3,
        "rng": np.random.default_rng(0),
        "interpolation_order": 1,
    }
    base.update(changes)
    return base


@pytest.mark.parametrize(
    ("changes", "name"),
    [
        ({"r0_500nm_m": 0.0}, "r0_500nm_m"),
        ({"r0_500nm_m": -0.1}, "r0_500nm_m"),
        ({"L0_m": 0.0}, "L0_m"),
        ({"L0_m": math.inf}, "L0_m"),
        ({"n_pixels": 1}, "n_pixels"),
        ({"n_pixels": 16.0}, "n_pixels"),
        ({"pixel_scale_m": -0.1}, "pixel_scale_m"),
        ({"frame_time_s": 0.0}, "frame_time_s"),
        ({"layers": []}, "layers"),
        ({"layers": [Layer(0.5, 1.0, 0.0), Layer(0.4, 1.0, 0.0)]}, "fractions"),
        ({"rng": 42}, "rng"),
        ({"interpolation_order": 2}, "interpolation_order"),
    ],
)
def test_bad_atmosphere_input_names_parameter(changes: dict[str, object], name: str) -> None:
    with pytest.raises(ValueError, match=name):
        Atmosphere(**_kwargs(**changes))  # type: ignore[arg-type]


def test_bad_layer_and_wavelength_input_names_parameter() -> None:
    with pytest.raises(ValueError, match="wind_speed_m_s"):
        Layer(1.0, -1.0, 0.0)
    with pytest.raises(ValueError, match="fraction"):
        Layer(0.0, 1.0, 0.0)
    with pytest.raises(ValueError, match="wind_direction_deg"):
        Layer(1.0, 1.0, math.nan)
    with pytest.raises(ValueError, match="wavelength_nm"):
        r0_at_wavelength(0.12, 0.0)
    with pytest.raises(ValueError, match="r0_500nm_m"):
        r0_at_wavelength(-0.12, 500.0)
