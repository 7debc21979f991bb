"""Turbulent atmosphere: von Karman phase screens in frozen flow, returned as OPD in nm.

Each layer is an aotools infinite von Karman phase screen
(:class:`aotools.turbulence.infinitephasescreen.PhaseScreenVonKarman`). The screen
itself only ever scrolls along its own row axis, one whole pixel per ``add_row``; the
wind direction and the sub-pixel part of the displacement are applied when the
``n_pixels x n_pixels`` pupil window is read out of the (larger) screen, with
coordinate grids that are built once at start-up.

Conventions (docs/architecture.md, "Conventions"):

- Images are (y, x): axis 0 is y, axis 1 is x.
- Wind direction 0 deg moves the turbulence towards +x (increasing axis-1 index),
  90 deg towards +y (increasing axis-0 index); angles increase from +x to +y.
- The OPD crosses the module border in nm. aotools screens are phase in rad at the
  wavelength r0 is given at (500 nm here), so ``OPD_nm = phase_rad * 500 / (2 pi)``;
  the OPD is achromatic, a band's phase is ``2 pi OPD / lambda``.
- r0 scales as ``r0(lambda) = r0_500 * (lambda / 500 nm) ** (6/5)``.
- Frame 0 is the screen as built; :meth:`Atmosphere.step` advances one frame and
  :meth:`Atmosphere.next_opd_nm` is ``step()`` followed by ``opd_nm()``.
"""

from __future__ import annotations

import copy
import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from aotools.turbulence.infinitephasescreen import PhaseScreenVonKarman
from scipy.ndimage import map_coordinates, spline_filter

from soapy_pwfs.errors import ParameterError

__all__ = ["REFERENCE_WAVELENGTH_NM", "Atmosphere", "Layer", "r0_at_wavelength"]

#: Wavelength (nm) at which r0 and the aotools screen phase are defined.
REFERENCE_WAVELENGTH_NM = 500.0

# Displacements closer than this (px) to a whole pixel are read by exact integer
# indexing; the skipped shift is far below anything the optics can resolve.
_INTEGER_TOL_PX = 1e-9

# Tolerance on the sum of the layer fractions.
_FRACTION_SUM_TOL = 1e-6

# Extra screen margin (px) for the cubic spline: its prefilter is a recursive filter
# whose boundary error decays by 0.268 per pixel, so 8 px keep it below 3e-5 of the
# edge error inside the window.
_SPLINE_MARGIN_PX = 8


def _check_positive(name: str, value: float, fix: str) -> float:
    """Return ``value`` as float, or raise ParameterError if it is not finite and > 0."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ParameterError(name, f"must be a positive number, got {value!r}; {fix}") from None
    if not math.isfinite(number) or number <= 0.0:
        raise ParameterError(name, f"must be finite and > 0, got {value!r}; {fix}")
    return number


@functools.lru_cache(maxsize=16)
def _screen_template(screen_size: int, pixel_scale_m: float, L0_m: float) -> PhaseScreenVonKarman:
    """aotools screen for r0 = 1 m whose extrusion matrices are shared (cached).

    Building the matrices (covariances, Cholesky, SVD) is most of an aotools screen's
    start-up cost (tens to hundreds of ms, and erratic where threaded BLAS contends for
    few cores); they do not depend on the seed and depend on r0 only through a scale.
    """
    return PhaseScreenVonKarman(screen_size, pixel_scale_m, 1.0, L0_m, random_seed=0)


def _new_screen(
    screen_size: int,
    pixel_scale_m: float,
    r0_500nm_m: float,
    L0_m: float,
    rng: np.random.Generator,
) -> PhaseScreenVonKarman:
    """Fresh aotools von Karman screen that reuses the cached extrusion matrices.

    Equivalent to ``PhaseScreenVonKarman(screen_size, pixel_scale_m, r0_500nm_m, L0_m,
    random_seed=rng)``: the phase covariance scales as r0^(-5/3), so A (a ratio of
    covariances) is unchanged and B (a square root of one) scales as r0^(-5/6).
    """
    template = _screen_template(screen_size, pixel_scale_m, L0_m)
    # Shallow copy: the matrices and stencil are shared read-only; add_row rebinds the
    # screen array rather than writing into it, so copies never disturb each other.
    screen = copy.copy(template)
    screen.r0 = r0_500nm_m
    screen.B_mat = template.B_mat * r0_500nm_m ** (-5.0 / 6.0)
    screen.random_seed = rng
    screen.make_initial_screen()
    return screen


def r0_at_wavelength(r0_500nm_m: float, wavelength_nm: float) -> float:
    """Fried parameter at another wavelength, from its value at 500 nm.

    Parameters
    ----------
    r0_500nm_m : float
        Fried parameter at 500 nm (m), > 0.
    wavelength_nm : float
        Wavelength (nm), > 0.

    Returns
    -------
    float
        ``r0_500nm_m * (wavelength_nm / 500) ** (6/5)`` (m).

    Raises
    ------
    ParameterError
        (a ValueError) if either argument is not finite and positive.
    """
    r0 = _check_positive("r0_500nm_m", r0_500nm_m, "give r0 at 500 nm in metres, e.g. 0.12")
    wl = _check_positive("wavelength_nm", wavelength_nm, "give the wavelength in nm, e.g. 1650")
    return r0 * (wl / REFERENCE_WAVELENGTH_NM) ** (6.0 / 5.0)


@dataclass(frozen=True)
class Layer:
    """One turbulent layer in frozen flow.

    Parameters
    ----------
    fraction : float
        Share of the integrated turbulence strength (Cn^2 dh) carried by this layer,
        > 0; the fractions of an atmosphere's layers sum to 1.
    wind_speed_m_s : float
        Wind speed (m/s), >= 0.
    wind_direction_deg : float
        Direction the turbulence moves towards (deg): 0 = +x (axis 1), 90 = +y (axis 0).
    """

    fraction: float
    wind_speed_m_s: float
    wind_direction_deg: float

    def __post_init__(self) -> None:
        fraction = float(self.fraction)
        if not math.isfinite(fraction) or fraction <= 0.0:
            raise ParameterError(
                "fraction",
                f"must be finite and > 0, got {self.fraction!r}; drop layers with no "
                "turbulence and give the others shares that sum to 1",
            )
        speed = float(self.wind_speed_m_s)
        if not math.isfinite(speed) or speed < 0.0:
            raise ParameterError(
                "wind_speed_m_s",
                f"must be finite and >= 0, got {self.wind_speed_m_s!r}; give the speed "
                "as a magnitude and the heading in wind_direction_deg",
            )
        if not math.isfinite(float(self.wind_direction_deg)):
            raise ParameterError(
                "wind_direction_deg",
                f"must be a finite angle in degrees, got {self.wind_direction_deg!r}",
            )


class _LayerScreen:
    """Internal state of one layer: the aotools screen and its read-out geometry.

    Parameters
    ----------
    layer : Layer
        Strength and wind of the layer.
    n_pixels : int
        Side of the returned window (px).
    screen_size : int
        Side of the square aotools screen (px); large enough for the rotated window
        plus one pixel of sub-pixel offset.
    pixel_scale_m : float
        Screen sampling (m/px).
    r0_500nm_m : float
        Fried parameter of the whole atmosphere at 500 nm (m).
    L0_m : float
        Outer scale (m).
    frame_time_s : float
        Time per frame (s).
    rng : numpy.random.Generator
        Generator owned by this layer alone.
    interpolation_order : int
        1 (bilinear) or 3 (cubic spline) for non-integer read-out.
    """

    def __init__(
        self,
        layer: Layer,
        n_pixels: int,
        screen_size: int,
        pixel_scale_m: float,
        r0_500nm_m: float,
        L0_m: float,
        frame_time_s: float,
        rng: np.random.Generator,
        interpolation_order: int,
    ) -> None:
        self.order = interpolation_order
        # Spline coefficients of the screen and the row count they were made for; the
        # screen only changes when rows are added, so they are reused in between.
        self._coeffs: np.ndarray | None = None
        self._coeffs_rows = -1
        # Cn^2 fraction f gives r0_layer^(-5/3) = f r0^(-5/3), so the layer phase
        # variances add up to that of the full r0.
        self.r0_500nm_m = r0_500nm_m * float(layer.fraction) ** (-3.0 / 5.0)
        self.shift_px_per_frame = float(layer.wind_speed_m_s) * frame_time_s / pixel_scale_m
        self.screen = _new_screen(screen_size, pixel_scale_m, self.r0_500nm_m, L0_m, rng)
        # Burn-in: scroll a whole screen's worth of rows through before frame 0. The
        # aotools start screen is an FFT screen (no subharmonics, no power above the
        # grid's Nyquist): its 1 px structure function is ~10 % low and it lacks the
        # largest scales. Rows made by add_row carry the exact von Karman covariance, so
        # after the burn-in frame 0 has the same statistics as every later frame.
        # Cost: screen_size add_row calls (~30 us each at 118 px).
        for _ in range(screen_size):
            self.screen.add_row()
        self.rows_added = 0

        theta = math.radians(float(layer.wind_direction_deg))
        quarter_turns = float(layer.wind_direction_deg) / 90.0
        self.axis_aligned = math.isclose(quarter_turns, round(quarter_turns), abs_tol=1e-12)
        if self.axis_aligned:
            # Exact cos/sin so that the coordinates of an axis-aligned window are whole
            # numbers and can be read by integer indexing, with no interpolation at all.
            k = round(quarter_turns) % 4
            cos_t, sin_t = ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))[k]
        else:
            cos_t, sin_t = math.cos(theta), math.sin(theta)

        # The screen content moves towards +row (aotools prepends the new row at
        # index 0). Map output offsets p = (px, py) to screen offsets so that the wind
        # direction d = (cos, sin) in the output lands on the screen's +row axis and
        # the map is a proper rotation (no mirror):
        #   screen_row = c_s + px cos + py sin,   screen_col = c_s + px sin - py cos.
        c_out = (n_pixels - 1) / 2.0
        c_scr = (screen_size - 1) / 2.0
        offsets = np.arange(n_pixels, dtype=np.float64) - c_out
        py, px = np.meshgrid(offsets, offsets, indexing="ij")
        rows = c_scr + px * cos_t + py * sin_t
        cols = c_scr + px * sin_t - py * cos_t
        self.base_coords = np.stack([rows, cols])
        # Buffer reused every frame so that read-out allocates nothing but its output.
        self._coords = self.base_coords.copy()
        if self.axis_aligned:
            # screen_size has the parity of n_pixels, so these are whole numbers.
            self.int_rows = np.rint(rows).astype(np.intp)
            self.int_cols = np.rint(cols).astype(np.intp)

    def advance_to(self, frame: int) -> None:
        """Scroll the screen so that it holds the whole-pixel part of frame ``frame``."""
        # Displacement from the frame number, not a running sum, so that round-off
        # does not accumulate over long runs.
        target = math.floor(frame * self.shift_px_per_frame + _INTEGER_TOL_PX)
        while self.rows_added < target:
            self.screen.add_row()
            self.rows_added += 1

    def phase_rad(self, frame: int) -> np.ndarray:
        """Window phase (rad at 500 nm), shape (n, n), for frame ``frame``.

        The screen must already have been advanced to ``frame``.
        """
        fraction = frame * self.shift_px_per_frame - self.rows_added
        scrn = self.screen.scrn
        if self.axis_aligned and abs(fraction) < _INTEGER_TOL_PX:
            return scrn[self.int_rows, self.int_cols]
        # Content that is now at screen row r was at r - fraction a fraction of a pixel
        # ago, so the window samples the screen `fraction` px upstream (-row).
        np.subtract(self.base_coords[0], fraction, out=self._coords[0])
        if self.order == 1:
            # Bilinear: cheap (4 taps, no prefilter) and frozen flow stays exact (a frame
            # moved by a whole-pixel vector samples the same points). Its smoothing acts
            # at the pixel scale: for oblique winds or half-pixel offsets D(1 px) comes
            # out ~20 % low, D(2 px) ~10 %, D(4 px) ~2 % (measured at r0 = 1.2 px).
            return map_coordinates(scrn, self._coords, order=1, mode="nearest", prefilter=False)
        if self._coeffs_rows != self.rows_added:
            self._coeffs = spline_filter(scrn, order=3, mode="nearest")
            self._coeffs_rows = self.rows_added
        # Cubic spline: D(1 px) ~6 % low, D(2 px) unbiased, for ~3x the read-out cost.
        return map_coordinates(self._coeffs, self._coords, order=3, mode="nearest", prefilter=False)


class Atmosphere:
    """Multi-layer von Karman turbulence in frozen flow, sampled on the phase grid.

    Parameters
    ----------
    n_pixels : int
        Side of the returned OPD map (px), >= 2.
    pixel_scale_m : float
        Sampling of the OPD map (m/px), > 0.
    r0_500nm_m : float
        Fried parameter of the whole atmosphere at 500 nm (m), > 0.
    L0_m : float
        Outer scale (m), finite and > 0. Very large values make the aotools covariance
        matrices ill-conditioned; tens of metres are usual.
    layers : Sequence[Layer]
        At least one layer; their fractions must sum to 1 within 1e-6.
    frame_time_s : float
        Time between frames (s), > 0.
    rng : numpy.random.Generator
        Source of all randomness. One independent child generator is spawned per layer
        (``rng.spawn``), so the parent's own stream is not consumed.
    interpolation_order : int
        Read-out interpolation for non-integer positions (oblique winds, sub-pixel
        offsets): 1 = bilinear (fastest; ~20 % low structure function at 1 px,
        ~10 % at 2 px), 3 = cubic spline (~6 % low at 1 px, ~3x the read-out cost).
        No default: ``atmosphere.interpolation_order`` is the one source (3).
        Axis-aligned whole-pixel shifts are read exactly either way.

    Notes
    -----
    Layer ``i`` has ``r0_i = r0 * fraction_i ** (-3/5)`` at 500 nm, so the layer
    structure functions add up to that of ``r0``. Each frame layer ``i`` moves by
    ``wind_speed * frame_time / pixel_scale`` px towards its wind direction. The aotools
    screen is ``ceil(n sqrt 2) + 4`` px wide (8 px more for the cubic spline, plus one
    to match the parity of ``n_pixels``) so that the window rotated to any direction,
    plus a sub-pixel offset of up to one pixel, stays inside it. Whole-pixel
    displacements are made with ``add_row``; the rest is an interpolated read-out (exact
    indexing for directions that are multiples of 90 deg with whole-pixel displacement).
    Before frame 0 a whole screen width of rows is scrolled through, so that frame 0 is
    made by the covariance-exact ``add_row`` rather than by aotools' FFT start screen
    (whose 1 px structure function is ~10 % low).

    The aotools extrusion matrices depend only on (screen size, pixel scale, L0) up to a
    factor ``r0 ** (-5/6)`` on B; they are computed once per process for each such
    triple and shared by every layer and every Atmosphere that uses it.

    Frame 0 is the screen as built. :meth:`opd_nm` returns the current frame,
    :meth:`step` moves on one frame, :meth:`next_opd_nm` does both in that order, so
    a loop that calls ``next_opd_nm`` each frame sees frames 1, 2, ...
    """

    def __init__(
        self,
        n_pixels: int,
        pixel_scale_m: float,
        r0_500nm_m: float,
        L0_m: float,
        layers: Sequence[Layer],
        frame_time_s: float,
        rng: np.random.Generator,
        *,
        interpolation_order: int,
    ) -> None:
        if interpolation_order not in (1, 3) or isinstance(interpolation_order, bool):
            raise ParameterError(
                "interpolation_order",
                f"must be 1 (bilinear) or 3 (cubic spline), got {interpolation_order!r}",
            )
        self.interpolation_order = int(interpolation_order)
        is_int = isinstance(n_pixels, (int, np.integer)) and not isinstance(n_pixels, bool)
        if not is_int or n_pixels < 2:
            raise ParameterError(
                "n_pixels",
                f"must be an integer >= 2, got {n_pixels!r}; give the phase px across the pupil",
            )
        self.n_pixels = int(n_pixels)
        self.pixel_scale_m = _check_positive(
            "pixel_scale_m", pixel_scale_m, "give the phase-grid sampling in m/px (D / n)"
        )
        self.r0_500nm_m = _check_positive(
            "r0_500nm_m", r0_500nm_m, "give r0 at 500 nm in metres, e.g. 0.12"
        )
        self.L0_m = _check_positive("L0_m", L0_m, "give the outer scale in metres, e.g. 25")
        self.frame_time_s = _check_positive(
            "frame_time_s", frame_time_s, "give 1 / frame rate in seconds, e.g. 0.001"
        )
        if not isinstance(rng, np.random.Generator):
            raise ParameterError(
                "rng",
                f"must be a numpy.random.Generator, got {type(rng).__name__}; "
                "pass numpy.random.default_rng(seed)",
            )
        layers = tuple(layers)
        if not layers:
            raise ParameterError("layers", "is empty; give at least one Layer")
        for i, layer in enumerate(layers):
            if not isinstance(layer, Layer):
                raise ParameterError("layers", f"item {i} is a {type(layer).__name__}, not a Layer")
        total = math.fsum(float(layer.fraction) for layer in layers)
        if abs(total - 1.0) > _FRACTION_SUM_TOL:
            raise ParameterError(
                "fractions",
                f"layer fractions sum to {total!r}, not 1 (within {_FRACTION_SUM_TOL}); "
                "normalise them by their sum",
            )
        self.layers: tuple[Layer, ...] = layers

        size = math.ceil(self.n_pixels * math.sqrt(2.0)) + 4
        if self.interpolation_order == 3:
            size += _SPLINE_MARGIN_PX
        # Same parity as the window, so that axis-aligned read-out lands on whole pixels.
        self.screen_size = size + ((size - self.n_pixels) % 2)

        children = rng.spawn(len(layers))
        self._screens = [
            _LayerScreen(
                layer,
                self.n_pixels,
                self.screen_size,
                self.pixel_scale_m,
                self.r0_500nm_m,
                self.L0_m,
                self.frame_time_s,
                child,
                self.interpolation_order,
            )
            for layer, child in zip(layers, children, strict=True)
        ]
        self._frame = 0
        # rad at 500 nm -> nm: OPD = phase * lambda_ref / (2 pi).
        self._nm_per_rad = REFERENCE_WAVELENGTH_NM / (2.0 * math.pi)

    @property
    def frame(self) -> int:
        """Index of the current frame (0 = the screen as built)."""
        return self._frame

    @property
    def layer_r0_500nm_m(self) -> tuple[float, ...]:
        """Fried parameter of each layer at 500 nm (m)."""
        return tuple(s.r0_500nm_m for s in self._screens)

    @property
    def shift_px_per_frame(self) -> tuple[float, ...]:
        """Displacement of each layer per frame (px)."""
        return tuple(s.shift_px_per_frame for s in self._screens)

    def r0_m(self, wavelength_nm: float = REFERENCE_WAVELENGTH_NM) -> float:
        """Fried parameter of the whole atmosphere at ``wavelength_nm`` (m).

        Parameters
        ----------
        wavelength_nm : float
            Wavelength (nm), > 0; default 500.
        """
        return r0_at_wavelength(self.r0_500nm_m, wavelength_nm)

    def step(self) -> None:
        """Advance every layer by one frame of frozen flow."""
        self._frame += 1
        for screen in self._screens:
            screen.advance_to(self._frame)

    def layer_opds_nm(self) -> np.ndarray:
        """OPD of each layer for the current frame.

        Returns
        -------
        numpy.ndarray
            Shape (n_layers, n, n), float64, nm.
        """
        out = np.empty((len(self._screens), self.n_pixels, self.n_pixels))
        for i, screen in enumerate(self._screens):
            np.multiply(screen.phase_rad(self._frame), self._nm_per_rad, out=out[i])
        return out

    def opd_nm(self) -> np.ndarray:
        """Turbulent OPD of the current frame, summed over layers.

        Returns
        -------
        numpy.ndarray
            Shape (n, n), float64, nm; (y, x).
        """
        total = np.zeros((self.n_pixels, self.n_pixels))
        for screen in self._screens:
            total += screen.phase_rad(self._frame)
        total *= self._nm_per_rad
        return total

    def next_opd_nm(self) -> np.ndarray:
        """Advance one frame (:meth:`step`) and return its OPD (:meth:`opd_nm`), nm."""
        self.step()
        return self.opd_nm()
