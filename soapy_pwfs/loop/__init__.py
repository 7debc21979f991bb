"""The closed loop: atmosphere -> DM -> WFS -> reconstructor -> integrator -> science.

:class:`Simulation` builds a plan into components and runs the one loop
(:mod:`soapy_pwfs.loop.engine`) on a frame source: the frame model, or the MKID photon
stream (:mod:`soapy_pwfs.loop.photon_stream`).
"""

from soapy_pwfs.loop.simulation import FrameCallback, Simulation
from soapy_pwfs.runtime.telemetry import LoopResult

__all__ = ["FrameCallback", "LoopResult", "Simulation"]
