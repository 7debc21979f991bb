"""Slopes -> modal estimate: the control matrix, or the on-line optical-gain
compensation when the configuration asks for it (issue 13)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from soapy_pwfs.assembly.build import Components
from soapy_pwfs.assembly.calibration import gain_compensation
from soapy_pwfs.control.integrator import Integrator


class Reconstruction:
    """Slopes -> modal estimate (nm RMS): the control matrix, or the on-line
    optical-gain compensation when the configuration asks for it (issue 13)."""

    def __init__(
        self,
        components: Components,
        integrator: Integrator,
        band_matrices: Callable[[], list[tuple[slice, np.ndarray]]],
    ) -> None:
        # float32 halves the matrix-vector product; slopes carry ~1e-4 photon noise.
        self.matrix = components.control.matrix.astype(np.float32)
        self.compensation = None
        if components.config.control.optical_gain_compensation != "none":
            # the simulation's per-band pseudo-inverses: made once, shared with the
            # per-band telemetry (one band: none, the compensation makes its own)
            shared = [matrix for _, matrix in band_matrices()] or None
            self.compensation = gain_compensation(components, shared)
        self.integrator = integrator
        self._applied = integrator.commands  # the previous frame's (DM steps for the gains)
        #: (bands, modes) this frame's per-band estimates, when the compensation made them
        self.band_modes: np.ndarray | None = None

    def estimate(self, slopes: np.ndarray, commands: np.ndarray) -> np.ndarray:
        """Modal estimate of one frame's slopes; ``commands``: those applied this frame."""
        compensation = self.compensation
        if compensation is not None:
            self.band_modes = compensation.update(slopes, commands - self._applied)
            self._applied = commands
            if compensation.mode == "reconstructor":
                return compensation.reconstruct(slopes)
            self.integrator.modal_gain = compensation.integrator_gain_factor()
        return self.matrix @ slopes.astype(self.matrix.dtype)
