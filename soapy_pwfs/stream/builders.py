"""Frame builders: how detected photons become the WFS frames the reconstructor sees.

A family (docs/design.md, section 1): ``frame_builder.type`` in the configuration picks a class
from :data:`FRAME_BUILDERS`; each class validates its own keys (errors name the YAML
key) and builds itself from the configuration. The stream loop feeds a builder with
time-sorted photon events (:meth:`push`) and tells it when each sub-step of the
modulation cycle ends (:meth:`end_substep`); the builder answers with at most one
finished frame per sub-step, because the DM can change only at sub-step boundaries.

* ``fixed_exposure``: one frame per modulation cycle (the frame loop's frames);
* ``sub_modulation``: a sliding window of whole cycles, updated every few sub-steps;
* ``fixed_count``: the last N detected photons, a new frame every M photons, so the
  frame rate follows the photon rate and every frame has the same photon noise.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import ClassVar, Protocol

import numpy as np

from soapy_pwfs.config.schema import SimulationConfig
from soapy_pwfs.errors import ConfigError


@dataclass
class BuiltFrame:
    """A finished WFS frame.

    Attributes
    ----------
    counts : numpy.ndarray
        ``(band, y, x)`` detected counts (float64).
    t_start_s, t_end_s : float
        Time span its photons cover [s]: the window of sub-steps, or the first and
        last photon (fixed count). ``t_end_s`` is when the frame is complete.
    n_photons : int
        Detected events in the frame.
    superseded : int
        Frames that completed earlier in the same sub-step and were replaced by this
        one (fixed count at high flux: the loop cannot update faster than the DM clock).
    """

    counts: np.ndarray
    t_start_s: float
    t_end_s: float
    n_photons: int
    superseded: int = 0


class FrameBuilder(Protocol):
    """What the stream loop needs from a frame builder."""

    type: ClassVar[str]

    def push(self, events: np.ndarray) -> None:
        """Take a time-sorted chunk of events (``photon_list.PHOTON_DTYPE`` fields)."""

    def end_substep(self, index: int, t_end_s: float) -> BuiltFrame | None:
        """Sub-step ``index`` (global count) has ended at ``t_end_s``; a frame or None."""


def _flat_index(events: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    ny, nx = shape
    band = events["band"].astype(np.int64)
    return (band * ny + events["y"]) * nx + events["x"]


class SlidingSubstepBuilder:
    """Frames of the last ``window`` sub-steps, one every ``update_every`` sub-steps.

    Parameters
    ----------
    shape : tuple of int
        Detector ``(ny, nx)``.
    n_bands : int
        Measured bands.
    window : int
        Sub-steps per frame.
    update_every : int
        Sub-steps between frames; frames end on multiples of it.
    substep_s : float
        Duration of one sub-step [s].
    """

    type: ClassVar[str] = "sub_modulation"

    def __init__(
        self,
        shape: tuple[int, int],
        n_bands: int,
        window: int,
        update_every: int,
        substep_s: float,
    ) -> None:
        self.shape = (int(shape[0]), int(shape[1]))
        self.n_bands = int(n_bands)
        self.window = int(window)
        self.update_every = int(update_every)
        self.substep_s = float(substep_s)
        self._size = self.n_bands * self.shape[0] * self.shape[1]
        self._current = np.zeros(self._size, dtype=np.int64)
        self._history: deque[np.ndarray] = deque()
        self._sum = np.zeros(self._size, dtype=np.int64)

    def push(self, events: np.ndarray) -> None:
        """Add events to the current sub-step."""
        if len(events):
            self._current += np.bincount(_flat_index(events, self.shape), minlength=self._size)

    def end_substep(self, index: int, t_end_s: float) -> BuiltFrame | None:
        """Close the sub-step; a frame when the window is full and an update is due."""
        self._history.append(self._current)
        self._sum += self._current
        self._current = np.zeros(self._size, dtype=np.int64)
        if len(self._history) > self.window:
            self._sum -= self._history.popleft()
        if len(self._history) < self.window or (index + 1) % self.update_every:
            return None
        counts = self._sum.reshape(self.n_bands, *self.shape).astype(np.float64)
        return BuiltFrame(
            counts,
            t_end_s - self.window * self.substep_s,
            t_end_s,
            int(self._sum.sum()),
        )

    @classmethod
    def validate(cls, config: SimulationConfig) -> None:
        """Keys of ``frame_builder.sub_modulation``."""
        fb = config.frame_builder
        window = fb.sub_modulation.window_substeps
        if window is not None and window % fb.n_substeps:
            raise ConfigError(
                "frame_builder.sub_modulation.window_substeps",
                f"must be a whole number of modulation cycles, a multiple of "
                f"frame_builder.n_substeps ({fb.n_substeps}) (got {window}); a frame of part "
                "of a cycle would need a calibration per modulation phase",
            )

    @classmethod
    def from_config(
        cls, config: SimulationConfig, shape: tuple[int, int], n_bands: int
    ) -> SlidingSubstepBuilder:
        """Builder for ``frame_builder.type: sub_modulation``."""
        fb = config.frame_builder
        window = fb.sub_modulation.window_substeps or fb.n_substeps
        return cls(
            shape, n_bands, window, fb.sub_modulation.update_every_substeps, _substep_s(config)
        )


class FixedExposureBuilder(SlidingSubstepBuilder):
    """One frame per modulation cycle: the frame loop's frames, made from photons."""

    type: ClassVar[str] = "fixed_exposure"

    @classmethod
    def validate(cls, config: SimulationConfig) -> None:
        """Frame-model-only keys must not be set when the stream is off."""
        fb = config.frame_builder
        if fb.stream:
            return
        defaults = type(fb)()
        for key in ("n_substeps", "latency_us", "photon_table_path", "turbulence_update"):
            if getattr(fb, key) != getattr(defaults, key):
                raise ConfigError(
                    f"frame_builder.{key}",
                    "is used only by the photon stream: set frame_builder.stream: true "
                    "(or another frame_builder.type), or remove the key",
                )

    @classmethod
    def from_config(
        cls, config: SimulationConfig, shape: tuple[int, int], n_bands: int
    ) -> FixedExposureBuilder:
        """Builder for ``frame_builder.type: fixed_exposure`` with ``stream: true``."""
        n = config.frame_builder.n_substeps
        return cls(shape, n_bands, n, n, _substep_s(config))


class FixedCountBuilder:
    """The last ``photons_per_frame`` detected photons, a frame every ``update_every``.

    Frame ``k`` ends at the photon whose running count is ``N + k M`` and holds the
    ``N`` photons up to and including it. When several such photons fall in one
    sub-step only the last frame is delivered (``superseded`` counts the others).

    Parameters
    ----------
    shape : tuple of int
        Detector ``(ny, nx)``.
    n_bands : int
        Measured bands.
    photons_per_frame : int
        N.
    update_every : int
        M, <= N.
    cycle_substeps : int or None
        Sub-steps per modulation cycle to close frames on whole cycles only (the
        fewest recent whole cycles holding >= N photons, once M new photons have
        arrived); None for the exact last-N-photons frame.
    """

    type: ClassVar[str] = "fixed_count"

    def __init__(
        self,
        shape: tuple[int, int],
        n_bands: int,
        photons_per_frame: int,
        update_every: int,
        cycle_substeps: int | None = None,
    ) -> None:
        self.cycle_substeps = None if cycle_substeps is None else int(cycle_substeps)
        self._cycles: deque[tuple[np.ndarray, int, float]] = deque()  # (hist, count, t0)
        self._cycle_hist: np.ndarray | None = None
        self._cycle_start_s = 0.0
        self._since_frame = 0
        self.shape = (int(shape[0]), int(shape[1]))
        self.n_bands = int(n_bands)
        self.photons_per_frame = int(photons_per_frame)
        self.update_every = int(update_every)
        self._size = self.n_bands * self.shape[0] * self.shape[1]
        self._hist = np.zeros(self._size, dtype=np.int64)
        self._index: deque[np.ndarray] = deque()  # flat pixel index of the window's events
        self._times: deque[np.ndarray] = deque()
        self._in_window = 0
        self.total = 0  # photons seen so far
        self._next_threshold = self.photons_per_frame
        self._ready: BuiltFrame | None = None
        self._completed_this_substep = 0

    def _add(self, flat: np.ndarray, times: np.ndarray) -> None:
        if not flat.size:
            return
        self._hist += np.bincount(flat, minlength=self._size)
        self._index.append(flat)
        self._times.append(times)
        self._in_window += flat.size
        self.total += flat.size
        excess = self._in_window - self.photons_per_frame
        while excess > 0:
            head = self._index[0]
            if head.size <= excess:
                self._hist -= np.bincount(head, minlength=self._size)
                self._index.popleft()
                self._times.popleft()
                self._in_window -= head.size
                excess -= head.size
            else:
                self._hist -= np.bincount(head[:excess], minlength=self._size)
                self._index[0] = head[excess:]
                self._times[0] = self._times[0][excess:]
                self._in_window -= excess
                excess = 0

    def push(self, events: np.ndarray) -> None:
        """Add events; remember the frame that ends at the last threshold photon."""
        n = len(events)
        if not n:
            return
        flat = _flat_index(events, self.shape)
        if self.cycle_substeps is not None:
            if self._cycle_hist is None:
                self._cycle_hist = np.zeros(self._size, dtype=np.int64)
            self._cycle_hist += np.bincount(flat, minlength=self._size)
            self.total += n
            self._since_frame += n
            return
        times = np.asarray(events["time_s"], dtype=np.float64)
        end = self.total + n
        if end < self._next_threshold:
            self._add(flat, times)
            return
        # Thresholds N + k M crossed inside this chunk: only the last one is kept.
        crossed = (end - self._next_threshold) // self.update_every + 1
        last = self._next_threshold + (crossed - 1) * self.update_every
        cut = last - self.total
        self._add(flat[:cut], times[:cut])
        self._ready = BuiltFrame(
            self._hist.reshape(self.n_bands, *self.shape).astype(np.float64),
            float(self._times[0][0]),
            float(times[cut - 1]),
            self._in_window,
        )
        self._completed_this_substep += int(crossed)
        self._next_threshold = last + self.update_every
        self._add(flat[cut:], times[cut:])

    def _end_substep_whole_cycles(self, index: int, t_end_s: float) -> BuiltFrame | None:
        if (index + 1) % self.cycle_substeps:
            return None
        hist = self._cycle_hist if self._cycle_hist is not None else np.zeros(self._size, int)
        self._cycles.append((hist, int(hist.sum()), self._cycle_start_s))
        self._cycle_hist, self._cycle_start_s = None, t_end_s
        # Keep the fewest recent cycles that hold N photons; older ones are not needed.
        held = sum(count for _, count, _ in self._cycles)
        while self._cycles and held - self._cycles[0][1] >= self.photons_per_frame:
            held -= self._cycles.popleft()[1]
        if held < self.photons_per_frame or self._since_frame < self.update_every:
            return None
        self._since_frame = 0
        counts = np.sum([h for h, _, _ in self._cycles], axis=0)
        return BuiltFrame(
            counts.reshape(self.n_bands, *self.shape).astype(np.float64),
            self._cycles[0][2],
            t_end_s,
            held,
        )

    def end_substep(self, index: int, t_end_s: float) -> BuiltFrame | None:
        """The latest frame completed during this sub-step, if any."""
        if self.cycle_substeps is not None:
            return self._end_substep_whole_cycles(index, t_end_s)
        frame, self._ready = self._ready, None
        if frame is not None:
            frame.superseded = self._completed_this_substep - 1
        self._completed_this_substep = 0
        return frame

    @classmethod
    def validate(cls, config: SimulationConfig) -> None:
        """Keys of ``frame_builder.fixed_count``."""
        fc = config.frame_builder.fixed_count
        if fc.update_every_photons > fc.photons_per_frame:
            raise ConfigError(
                "frame_builder.fixed_count.update_every_photons",
                f"must be <= frame_builder.fixed_count.photons_per_frame "
                f"({fc.photons_per_frame}) (got {fc.update_every_photons}); otherwise "
                "photons between frames are thrown away",
            )

    @classmethod
    def from_config(
        cls, config: SimulationConfig, shape: tuple[int, int], n_bands: int
    ) -> FixedCountBuilder:
        """Builder for ``frame_builder.type: fixed_count``."""
        fb = config.frame_builder
        fc = fb.fixed_count
        cycle = fb.n_substeps if fc.whole_cycles else None
        return cls(shape, n_bands, fc.photons_per_frame, fc.update_every_photons, cycle)


#: frame_builder.type -> class.
FRAME_BUILDERS: dict[str, type] = {
    cls.type: cls for cls in (FixedExposureBuilder, FixedCountBuilder, SlidingSubstepBuilder)
}


def _substep_s(config: SimulationConfig) -> float:
    return 1.0 / config.loop.frame_rate_hz / config.frame_builder.n_substeps


def uses_stream(config: SimulationConfig) -> bool:
    """True when the loop runs on the photon stream rather than the frame model."""
    fb = config.frame_builder
    return fb.type != "fixed_exposure" or fb.stream


def validate_frame_builder(
    config: SimulationConfig, modulation_points: tuple[int, ...] | None
) -> None:
    """Raise :class:`ConfigError` for an inconsistent ``frame_builder`` section.

    ``modulation_points``: points of each band's modulation cycle, as the sensor builds
    them (None: a sensor without a modulation cycle, which the stream cannot cut; the
    assembly refuses that, and a detector that cannot stream, by their capabilities).
    """
    fb = config.frame_builder
    FRAME_BUILDERS[fb.type].validate(config)
    if not uses_stream(config):
        return
    if modulation_points is None:
        return  # refused by the assembly (a sensor without a modulation cycle)
    points = list(modulation_points)
    bad = [p for p in points if p % fb.n_substeps]
    if bad:
        divisors = [d for d in range(1, min(points) + 1) if all(p % d == 0 for p in points)]
        raise ConfigError(
            "frame_builder.n_substeps",
            f"must divide the modulation points of every band ({points}) (got "
            f"{fb.n_substeps}); use one of {divisors} or set wfs.modulation_points",
        )
    path = fb.photon_table_path
    if path is not None and not path.lower().endswith((".npz", ".h5", ".hdf5")):
        raise ConfigError(
            "frame_builder.photon_table_path",
            f"must name an .npz file, or .h5 / .hdf5 for the MKIDPipeline layout (got {path!r})",
        )
    if path is not None and path.lower().endswith((".h5", ".hdf5")):
        try:
            import h5py  # noqa: F401
        except ImportError:
            raise ConfigError(
                "frame_builder.photon_table_path",
                "an .h5 photon table needs h5py: pip install -e '.[hdf5]', or name an .npz",
            ) from None
    if not math.isfinite(fb.sample_period_us):
        raise ConfigError("frame_builder.sample_period_us", "must be finite")


def frame_builder_warnings(config: SimulationConfig, photons_per_cycle: float) -> list[str]:
    """Advice that does not stop a run: fixed-count frames shorter than a cycle.

    ``photons_per_cycle``: mean detected photons per modulation cycle, all bands.
    """
    fb = config.frame_builder
    if fb.type != "fixed_count" or fb.fixed_count.whole_cycles:
        return []
    per_cycle = float(photons_per_cycle)
    n = fb.fixed_count.photons_per_frame
    if n >= 0.9 * per_cycle:
        return []
    return [
        f"frame_builder.fixed_count.photons_per_frame: {n} photons last {n / per_cycle:.2f} "
        f"of a modulation cycle ({per_cycle:.0f} photons per cycle): such frames see part "
        "of the modulation circle and their slopes do not match the full-cycle "
        f"calibration. Use >= {per_cycle:.0f} photons or a fainter star."
    ]


def make_frame_builder(
    config: SimulationConfig, shape: tuple[int, int], n_bands: int
) -> FrameBuilder:
    """The configured builder for a detector of ``shape`` with ``n_bands`` bands."""
    return FRAME_BUILDERS[config.frame_builder.type].from_config(config, shape, n_bands)
