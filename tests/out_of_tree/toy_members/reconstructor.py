"""``control.reconstructor: oot_tikhonov``: Tikhonov-regularised least squares."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from soapy_pwfs.config.registry import RECONSTRUCTORS
from soapy_pwfs.control.reconstructor import ControlMatrix


@RECONSTRUCTORS.register("oot_tikhonov")
@dataclass(frozen=True)
class TikhonovReconstructor:
    """``(H^T H + alpha s_max^2 I)^-1 H^T``."""

    alpha: float = 1e-2
    noise_weighted: ClassVar[bool] = False
    least_squares: ClassVar[bool] = False
    type_name: ClassVar[str]

    @classmethod
    def from_config(cls, config) -> TikhonovReconstructor:
        return cls()

    def control_matrix(self, interaction, noise_variance, mode_variance_nm2) -> ControlMatrix:
        h = np.asarray(interaction, dtype=float)
        s = np.linalg.svd(h, compute_uv=False)
        normal = h.T @ h + self.alpha * s[0] ** 2 * np.eye(h.shape[1])
        return ControlMatrix(np.linalg.solve(normal, h.T), s, 0, ())
