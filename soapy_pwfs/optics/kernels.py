"""Hot loops of the pyramid model, compiled with numba, with NumPy twins.

Two loops surround each batched inverse FFT: writing ``focal field x shifted mask`` into
the FFT buffer, and adding ``|pupil field|^2`` into the band's intensity. In NumPy each
is several passes over arrays that do not fit in cache; fused and run on FFT-sized
chunks they cost a fraction of the FFT itself (see ``soapy_pwfs bench``).

The pyramid mask is separable, ``mask(v) = mask_y(v_y) * mask_x(v_x)``, so a modulation
point is described by two vectors of length M instead of an M x M array.

numba is already a dependency of aotools; the NumPy versions are the reference for
tests and the seam for other array back ends (CuPy takes the NumPy code unchanged).
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, fastmath=True, nogil=True)
def fill_masked_fields(
    fields: np.ndarray,
    item_field: np.ndarray,
    item_point: np.ndarray,
    mask_x: np.ndarray,
    mask_y: np.ndarray,
    out: np.ndarray,
    count: int,
) -> None:  # pragma: no cover - compiled; tested through its NumPy twin
    """out[i] = fields[item_field[i]] * mask_y[p][:, None] * mask_x[p][None, :]."""
    ny = out.shape[1]
    nx = out.shape[2]
    for i in range(count):
        f = fields[item_field[i]]
        ax = mask_x[item_point[i]]
        by = mask_y[item_point[i]]
        o = out[i]
        for y in range(ny):
            b = by[y]
            fy = f[y]
            oy = o[y]
            for x in range(nx):
                oy[x] = fy[x] * (ax[x] * b)


@numba.njit(cache=True, fastmath=True, nogil=True)
def accumulate_intensity(
    pupil_fields: np.ndarray, item_field: np.ndarray, count: int, intensity: np.ndarray
) -> None:  # pragma: no cover - compiled; tested through its NumPy twin
    """intensity[item_field[i]] += |pupil_fields[i]|^2 for the first ``count`` items."""
    ny = pupil_fields.shape[1]
    nx = pupil_fields.shape[2]
    for i in range(count):
        acc = intensity[item_field[i]]
        z = pupil_fields[i]
        for y in range(ny):
            ay = acc[y]
            zy = z[y]
            for x in range(nx):
                v = zy[x]
                ay[x] += v.real * v.real + v.imag * v.imag


@numba.njit(cache=True, fastmath=True, nogil=True)
def fill_column_masked(
    rows: np.ndarray,
    item_source: np.ndarray,
    item_point: np.ndarray,
    mask_y: np.ndarray,
    out: np.ndarray,
    count: int,
) -> None:  # pragma: no cover - compiled; tested through the propagation it serves
    """out[j] = rows[item_source[j]] * mask_y[item_point[j]][:, None]."""
    ny = out.shape[1]
    nx = out.shape[2]
    for j in range(count):
        r = rows[item_source[j]]
        by = mask_y[item_point[j]]
        o = out[j]
        for y in range(ny):
            b = by[y]
            ry = r[y]
            oy = o[y]
            for x in range(nx):
                oy[x] = ry[x] * b


@numba.njit(cache=True, fastmath=True, nogil=True)
def accumulate_binned_intensity(
    pupil_fields: np.ndarray,
    item_field: np.ndarray,
    count: int,
    intensity: np.ndarray,
    factor: int,
) -> None:  # pragma: no cover - compiled; tested through the propagation it serves
    """intensity[f][y // factor, x // factor] += |pupil_fields[i][y, x]|^2.

    Binning while accumulating skips a full-resolution intensity array and a
    reshape-sum per frame.
    """
    nyb = intensity.shape[1]
    nxb = intensity.shape[2]
    for i in range(count):
        acc = intensity[item_field[i]]
        z = pupil_fields[i]
        for yb in range(nyb):
            ay = acc[yb]
            for dy in range(factor):
                zy = z[yb * factor + dy]
                for xb in range(nxb):
                    s = 0.0
                    for dx in range(factor):
                        v = zy[xb * factor + dx]
                        s += v.real * v.real + v.imag * v.imag
                    ay[xb] += s


@numba.njit(cache=True, fastmath=True, nogil=True)
def write_pupil_field(
    out: np.ndarray,
    row0: int,
    col0: int,
    amplitude: np.ndarray,
    opd_nm: np.ndarray,
    phase_per_nm: float,
) -> None:  # pragma: no cover - compiled; tested through the propagation it serves
    """out[row0:, col0:] = amplitude * exp(i phase_per_nm * opd), the rest untouched."""
    n = opd_nm.shape[0]
    for y in range(n):
        for x in range(opd_nm.shape[1]):
            phase = phase_per_nm * opd_nm[y, x]
            out[row0 + y, col0 + x] = amplitude[y, x] * (np.cos(phase) + 1j * np.sin(phase))


def fill_masked_fields_numpy(fields, item_field, item_point, mask_x, mask_y, out, count):
    """NumPy twin of :func:`fill_masked_fields`."""
    sel = slice(0, count)
    np.multiply(
        fields[item_field[sel]],
        mask_y[item_point[sel]][:, :, None] * mask_x[item_point[sel]][:, None, :],
        out=out[sel],
    )


def accumulate_intensity_numpy(pupil_fields, item_field, count, intensity):
    """NumPy twin of :func:`accumulate_intensity`."""
    power = pupil_fields[:count].real ** 2 + pupil_fields[:count].imag ** 2
    np.add.at(intensity, item_field[:count], power)


KERNELS = {
    "numba": (fill_masked_fields, accumulate_intensity),
    "numpy": (fill_masked_fields_numpy, accumulate_intensity_numpy),
}
