"""Where the loop's measurements come from: the frame model, or the MKID photon stream.

The one loop (:mod:`soapy_pwfs.loop.engine`) runs on the clock of sub-steps of the
modulation cycle and asks its frame source, at each sub-step, for a measurement of the
residual. The frame model has one sub-step per cycle and always answers (one detector
frame per loop frame); the photon stream (:mod:`soapy_pwfs.loop.photon_stream`) draws
the sub-step's photons and answers when its frame builder finishes a frame.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from soapy_pwfs.families.sensor import PolychromaticSensor
from soapy_pwfs.physics.atmosphere import Atmosphere


@dataclass(frozen=True)
class Measurement:
    """A finished WFS frame, ready for the reconstructor.

    Attributes
    ----------
    frames : numpy.ndarray
        ``(band, y, x)`` detected counts.
    slopes : numpy.ndarray
        ``(n_slopes,)`` slope vector.
    due_substep : int
        The sub-step from whose start the command computed from it acts.
    """

    frames: np.ndarray
    slopes: np.ndarray
    due_substep: int


class FrameSource(Protocol):
    """What the loop needs from a source of measurements."""

    #: Sub-steps per loop frame (one modulation cycle).
    n_substeps: int
    #: Read the atmosphere every sub-step (False: once per loop frame).
    turbulence_every_substep: bool
    #: The atmosphere this source's clock reads.
    atmosphere: Atmosphere
    #: ``last_frames`` of a run that made no measurement.
    initial_frames: np.ndarray | None

    def sense(
        self, residual: np.ndarray, substep: int, after_optics: Callable[[], object]
    ) -> Measurement | None:
        """Sense sub-step ``substep`` (global count); ``after_optics`` once the optics
        are done (the loop starts its side work there)."""
        ...

    def finish(self, cycles_done: int, applied_substeps: list[int | None]) -> dict | None:
        """End of the run: the source's own telemetry for the result (or None).

        ``applied_substeps``: for each measurement, the sub-step its command reached
        the DM (None: not before the end).
        """
        ...


class FrameModelSource:
    """The frame model: one detector frame per loop frame, detected at once.

    Parameters
    ----------
    sensor : PolychromaticSensor
    atmosphere : Atmosphere
        Read once per loop frame.
    rng : numpy.random.Generator
        The photon (and read) noise.
    """

    n_substeps = 1
    turbulence_every_substep = True
    initial_frames = None

    def __init__(
        self, sensor: PolychromaticSensor, atmosphere: Atmosphere, rng: np.random.Generator
    ) -> None:
        self.sensor = sensor
        self.atmosphere = atmosphere
        self.rng = rng

    def sense(
        self, residual: np.ndarray, substep: int, after_optics: Callable[[], object]
    ) -> Measurement:
        """Optics, detector and slopes of one frame; its command acts from the next."""
        frames, slopes = self.sensor.measure(residual, self.rng, after_optics=after_optics)
        return Measurement(frames, slopes, substep + 1)

    def finish(self, cycles_done: int, applied_substeps: list[int | None]) -> None:
        """Nothing of its own to report."""
        return None
