"""Hot loops of the pyramid model, compiled with numba, with NumPy twins.

Two loops surround each batched inverse FFT: writing ``focal field x shifted mask`` into
the FFT buffer, and adding ``|pupil field|^2`` into the band's intensity. In NumPy each
is several passes over arrays that do not fit in cache; fused and run on FFT-sized
chunks they cost a fraction of the FFT itself (see ``soapy_pwfs bench``).

The pyramid mask is separable, ``mask(v) = mask_y(v_y) * mask_x(v_x)``, so a modulation
point is described by two vectors of length M instead of an M x M array.

numba is already a dependency of aotools; the NumPy versions are the reference for
tests and the seam for other array back ends (CuPy takes the NumPy code unchanged).
Every propagation method takes all its loops from one :class:`KernelSet`, so
``kernels="numpy"`` runs no compiled code on any path.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from soapy_pwfs.errors import ParameterError
from soapy_pwfs.runtime.compiled import compiled


@compiled(fastmath=True)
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


@compiled(fastmath=True)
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


@compiled(fastmath=True)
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


@compiled(fastmath=True)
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


@compiled(fastmath=True)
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


def fill_column_masked_numpy(rows, item_source, item_point, mask_y, out, count):
    """NumPy twin of :func:`fill_column_masked`."""
    sel = slice(0, count)
    np.multiply(rows[item_source[sel]], mask_y[item_point[sel]][:, :, None], out=out[sel])


def accumulate_binned_intensity_numpy(pupil_fields, item_field, count, intensity, factor):
    """NumPy twin of :func:`accumulate_binned_intensity`."""
    z = pupil_fields[:count]
    power = z.real**2 + z.imag**2
    n, ny, nx = power.shape
    binned = power.reshape(n, ny // factor, factor, nx // factor, factor).sum(axis=(2, 4))
    np.add.at(intensity, item_field[:count], binned)


def write_pupil_field_numpy(out, row0, col0, amplitude, opd_nm, phase_per_nm):
    """NumPy twin of :func:`write_pupil_field`."""
    ny, nx = opd_nm.shape
    phase = phase_per_nm * opd_nm
    out[row0 : row0 + ny, col0 : col0 + nx] = amplitude * (np.cos(phase) + 1j * np.sin(phase))


@dataclass(frozen=True)
class KernelSet:
    """The loops of one implementation; every propagation method takes its loops here.

    Attributes
    ----------
    fill_masked_fields, accumulate_intensity, fill_column_masked,
    accumulate_binned_intensity, write_pupil_field : callable
        With the signatures of the numba functions of the same names.
    """

    fill_masked_fields: Callable[..., None]
    accumulate_intensity: Callable[..., None]
    fill_column_masked: Callable[..., None]
    accumulate_binned_intensity: Callable[..., None]
    write_pupil_field: Callable[..., None]


KERNELS: dict[str, KernelSet] = {
    "numba": KernelSet(
        fill_masked_fields,
        accumulate_intensity,
        fill_column_masked,
        accumulate_binned_intensity,
        write_pupil_field,
    ),
    "numpy": KernelSet(
        fill_masked_fields_numpy,
        accumulate_intensity_numpy,
        fill_column_masked_numpy,
        accumulate_binned_intensity_numpy,
        write_pupil_field_numpy,
    ),
}


def kernel_set(name: str) -> KernelSet:
    """The loops named ``name`` ("numba" or "numpy").

    Raises
    ------
    ParameterError
        Naming ``kernels`` for any other name.
    """
    if name not in KERNELS:
        raise ParameterError("kernels", f"must be one of {sorted(KERNELS)} (got {name!r})")
    return KERNELS[name]
