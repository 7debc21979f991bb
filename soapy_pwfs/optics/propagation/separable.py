"""Separable shifted-mask propagation (the default): the fastest exact method.

The mask is separable, ``M(v) = M_y(v_y) M_x(v_x)``, so the inverse 2-D FFT of ``F M``
is a row transform of ``F M_x`` followed by a column transform after multiplying row
``y`` by ``M_y(v_y)``. Points at angles ``theta`` and ``-theta`` have the same ``m_x``:
they share the row stage, which removes about a quarter of the FFT work.

Every FFT runs single-threaded on one worker thread per ``backend.threads``: on small
batches that beats multi-threaded FFTW, and the kernels (which release the GIL) run in
parallel too.
"""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from soapy_pwfs.optics.fft import FFTBackend
from soapy_pwfs.optics.kernels import KernelSet
from soapy_pwfs.optics.propagation.base import PropagationMethod
from soapy_pwfs.optics.propagation.layout import PropagationLayout

_POOLS: dict[int, ThreadPoolExecutor] = {}
_POOLS_LOCK = threading.Lock()


def shared_pool(n_workers: int) -> ThreadPoolExecutor:
    """One thread pool per worker count for the whole process (threads idle cheaply;
    a pool per sensor would leave threads behind in long sweeps)."""
    with _POOLS_LOCK:  # two sensors built at once must not make two pools
        pool = _POOLS.get(n_workers)
        if pool is None:
            pool = _POOLS[n_workers] = ThreadPoolExecutor(
                max_workers=n_workers, thread_name_prefix="soapy_pwfs-fft"
            )
    return pool


@dataclass(frozen=True)
class RowGroups:
    """Points of one band sharing ``m_x``, hence the row stage.

    Attributes
    ----------
    band : numpy.ndarray
        Band of each group.
    members : list of numpy.ndarray
        Point indices of each group (one point, or the two of a +-theta pair).
    mask_x : numpy.ndarray
        (groups, size) row factor of each group.
    mask_y : numpy.ndarray
        (groups, size) column factor of the last point of each group, applied before
        the row FFT (a constant per row commutes with it).
    ratio : numpy.ndarray
        (groups, size) column factor of the first point of a pair over that of the
        last (1 for single points): the first point's field is a scaled copy.
    """

    band: np.ndarray
    members: list[np.ndarray]
    mask_x: np.ndarray
    mask_y: np.ndarray
    ratio: np.ndarray


def row_groups(layout: PropagationLayout, mask_y: np.ndarray, mask_x: np.ndarray) -> RowGroups:
    """Group the points of each band that share m_x (they share the row stage)."""
    index: dict[tuple[int, float], int] = {}
    group_of_point = np.empty(len(layout.points_px), dtype=np.int64)
    first = []
    for p, (band, mx) in enumerate(zip(layout.band_of_point, layout.points_px[:, 1], strict=True)):
        key = (int(band), round(float(mx), 9))
        if key not in index:
            index[key] = len(index)
            first.append(p)
        group_of_point[p] = index[key]
    members = [np.flatnonzero(group_of_point == g) for g in range(len(first))]
    # The last point of a group is transformed in place; the other point of a
    # +-theta pair is a copy scaled by the ratio of the two row factors.
    last_mask_y = np.ascontiguousarray(mask_y[[m[-1] for m in members]])
    ratio = np.ones_like(last_mask_y)
    for g, group in enumerate(members):
        if len(group) == 2:
            ratio[g] = mask_y[group[0]] * np.conj(mask_y[group[1]])
    return RowGroups(
        layout.band_of_point[first],
        members,
        np.ascontiguousarray(mask_x[first]),
        last_mask_y,
        ratio,
    )


def separable_schedule(groups: RowGroups, n_bands: int, n_opd: int, max_items: int) -> list:
    """Chunks of (row items, pair-copy items) for ``n_opd`` OPDs.

    Each chunk is ``(row_field, row_group, pair_source, pair_group, pair_field)``: the
    field and group of each row-stage item, then for each pair copy the row item it
    copies, its group and its field. A chunk holds at most ``max_items`` FFTs.
    """
    chunks, rows, pairs = [], [], []

    def close() -> None:
        if rows:
            r = np.array(rows, dtype=np.int64).reshape(-1, 2)
            q = np.array(pairs, dtype=np.int64).reshape(-1, 3)
            chunks.append(
                tuple(
                    np.ascontiguousarray(a) for a in (r[:, 0], r[:, 1], q[:, 0], q[:, 1], q[:, 2])
                )
            )
            rows.clear()
            pairs.clear()

    for i in range(n_opd):
        for g, members in enumerate(groups.members):
            field = i * n_bands + int(groups.band[g])
            if rows and len(rows) + len(pairs) + len(members) > max_items:
                close()
            if len(members) == 2:
                pairs.append((len(rows), g, field))
            rows.append((field, g))
    close()
    return chunks


class SeparablePropagation(PropagationMethod):
    """Row stage shared by +-theta, column stage per point, on worker threads.

    Returns images binned while they accumulate.

    Parameters
    ----------
    layout : PropagationLayout
        Shared grids, pupil, bands and points.
    backend : FFTBackend
        Precision, planner and number of worker threads.
    kernels : KernelSet
        Field writing, mask filling and accumulation loops.
    chunk_bytes : int
        FFT buffer per chunk of the schedule, bytes.
    """

    binned_while_accumulating = True

    def __init__(
        self,
        layout: PropagationLayout,
        backend: FFTBackend,
        kernels: KernelSet,
        chunk_bytes: int,
    ) -> None:
        super().__init__(layout, backend, kernels, chunk_bytes)
        mask_y, mask_x = layout.face_masks(shifted=True)
        self.groups = row_groups(layout, mask_y, mask_x)
        # The point each row item (transformed in place) and each pair copy stands for,
        # where images are kept per point.
        self._row_point = np.array([m[-1] for m in self.groups.members], dtype=np.int64)
        self._pair_point = np.array([m[0] for m in self.groups.members], dtype=np.int64)
        self._schedules: dict[int, list] = {}
        self._worker_backends: list[FFTBackend] | None = None
        self._pool: ThreadPoolExecutor | None = None
        self._forward_plans: dict[int, tuple] = {}

    def schedule(self, n_opd: int) -> list:
        """The chunks of :func:`separable_schedule` for ``n_opd`` OPDs, cached."""
        cached = self._schedules.get(n_opd)
        if cached is None:
            size = self.layout.fft_size
            item_bytes = size**2 * np.dtype(self.backend.complex_dtype).itemsize
            max_items = max(2, self.chunk_bytes // item_bytes)
            cached = separable_schedule(self.groups, self.layout.n_bands, n_opd, max_items)
            self._schedules[n_opd] = cached
        return cached

    def workers(self) -> list[FFTBackend]:
        """One single-threaded FFT backend per worker thread (own plans and buffers)."""
        if self._worker_backends is None:
            b = self.backend
            self._worker_backends = [
                FFTBackend(b.precision, 1, b.planner, b.use_pyfftw, b.wisdom)
                for _ in range(b.threads)
            ]
        return self._worker_backends

    def _executor(self) -> ThreadPoolExecutor:
        if self._pool is None:
            self._pool = shared_pool(len(self.workers()))
        return self._pool

    def forward(self, opd: np.ndarray) -> np.ndarray:
        """Pupil fields and their forward FFTs, split over the worker threads.

        Every FFT runs single-threaded on its own worker thread: FFTW's threads spin
        after a multi-threaded transform and would steal the cores the workers need
        next (measured: 12.9 vs 7.6 ms per two-band frame).
        """
        lay = self.layout
        n_fields = len(opd) * lay.n_bands
        cached = self._forward_plans.get(n_fields)
        workers = self.workers()
        if cached is None:
            fields = workers[0].aligned_zeros((n_fields, lay.fft_size, lay.fft_size))
            bounds = np.linspace(0, n_fields, min(len(workers), n_fields) + 1).astype(int)
            parts = [
                (lo, hi, w.plan_on_array(fields[lo:hi], forward=True))
                for w, lo, hi in zip(workers, bounds[:-1], bounds[1:], strict=False)
            ]
            cached = self._forward_plans[n_fields] = (fields, parts)
        fields, parts = cached

        def run(lo: int, hi: int, plan) -> None:
            fields[lo:hi] = 0
            for f in range(lo, hi):
                lay.write_field(self.kernels, fields[f], opd[f // lay.n_bands], f % lay.n_bands)
            plan.execute()

        if len(parts) == 1:
            run(*parts[0])
        else:
            for future in [self._executor().submit(run, *part) for part in parts]:
                future.result()
        return fields

    def propagate(
        self, opd: np.ndarray, bin_factor: int = 1, per_point: bool = False
    ) -> np.ndarray:
        """Sum over points of ``|pupil field|^2``, (N*band, side, side) binned by
        ``bin_factor``, unscaled; ``per_point``: each point's own ``|pupil field|^2``,
        (N*points, side, side), points in the layout's order."""
        fields = self.forward(opd)
        n_out = len(opd) * (len(self.layout.points_px) if per_point else self.layout.n_bands)
        schedule = self.schedule(len(opd))
        workers = self.workers()
        side = self.layout.fft_size // bin_factor
        shape = (n_out, side, side)
        if len(workers) == 1 or len(schedule) == 1:
            return self._run_chunks(workers[0], fields, schedule, shape, bin_factor, per_point)
        pool = self._executor()
        parts = [schedule[i :: len(workers)] for i in range(len(workers))]
        futures = [
            pool.submit(self._run_chunks, w, fields, part, shape, bin_factor, per_point)
            for w, part in zip(workers, parts, strict=True)
            if part
        ]
        results = [f.result() for f in futures]
        total = results[0]
        for other in results[1:]:
            total += other
        return total

    def _run_chunks(
        self,
        backend: FFTBackend,
        fields: np.ndarray,
        chunks: list,
        shape: tuple[int, int, int],
        bin_factor: int,
        per_point: bool = False,
    ) -> np.ndarray:
        k, groups = self.kernels, self.groups
        size = self.layout.fft_size
        n_bands, n_points = self.layout.n_bands, len(self.layout.points_px)
        intensity = np.zeros(shape, dtype=backend.real_dtype)
        for row_field, row_group, pair_source, pair_group, pair_field in chunks:
            n_rows, n_pairs = len(row_field), len(pair_group)
            row_target, pair_target = row_field, pair_field
            if per_point:
                row_target = (row_field // n_bands) * n_points + self._row_point[row_group]
                pair_target = (pair_field // n_bands) * n_points + self._pair_point[pair_group]
            row_plan = backend.plan((n_rows, size, size), False, axes=(-1,))
            in_place = backend.plan((n_rows, size, size), False, axes=(-2,), on=row_plan)
            # F * M_x * M_y(last point): the row factor commutes with the row FFT.
            k.fill_masked_fields(
                fields, row_field, row_group, groups.mask_x, groups.mask_y, row_plan.buffer, n_rows
            )
            row_plan.execute()
            if n_pairs:
                pair_plan = backend.plan((n_pairs, size, size), False, axes=(-2,))
                k.fill_column_masked(
                    row_plan.buffer,
                    pair_source,
                    pair_group,
                    groups.ratio,
                    pair_plan.buffer,
                    n_pairs,
                )
                pair_plan.execute()
                k.accumulate_binned_intensity(
                    pair_plan.buffer, pair_target, n_pairs, intensity, bin_factor
                )
            in_place.execute()
            k.accumulate_binned_intensity(
                row_plan.buffer, row_target, n_rows, intensity, bin_factor
            )
        return intensity
