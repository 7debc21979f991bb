"""Reconstructors: the interaction matrix -> the control matrix.

- ``svd``: truncated SVD pseudo-inverse (the paper).
- ``weighted``: the same with each slope row weighted by 1 / its noise std (weighted
  least squares, the paper's suggested future work).
- ``mmse``: minimum-variance reconstructor with a KL prior and the same noise model.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from soapy_pwfs.config.registry import RECONSTRUCTORS
from soapy_pwfs.config.schema import SimulationConfig
from soapy_pwfs.control.reconstructor import (
    ControlMatrix,
    mmse_control_matrix,
    normal_equations_control_matrix,
    svd_control_matrix,
)
from soapy_pwfs.errors import ConfigError


@RECONSTRUCTORS.register("svd")
@dataclass(frozen=True)
class SVDReconstructor:
    """Pseudo-inverse, ``control.svd_truncate_count`` / ``control.svd_rcond`` removed."""

    truncate_count: int = 0
    rcond: float | None = None
    inverse: str = "svd"
    noise_weighted: ClassVar[bool] = False
    least_squares: ClassVar[bool] = True
    type_name: ClassVar[str]

    @classmethod
    def from_config(cls, config: SimulationConfig) -> SVDReconstructor:
        ctl = config.control
        if ctl.svd_truncate_count >= config.dm.n_modes:
            raise ConfigError(
                "control.svd_truncate_count",
                f"must be smaller than dm.n_modes ({config.dm.n_modes})",
            )
        return cls(ctl.svd_truncate_count, ctl.svd_rcond, ctl.inverse)

    def control_matrix(
        self,
        interaction: np.ndarray,
        noise_variance: Callable[[], np.ndarray],
        mode_variance_nm2: Callable[[], np.ndarray],
    ) -> ControlMatrix:
        weights = 1.0 / np.sqrt(noise_variance()) if self.noise_weighted else None
        invert = svd_control_matrix if self.inverse == "svd" else normal_equations_control_matrix
        return invert(interaction, self.truncate_count, self.rcond, weights)


@RECONSTRUCTORS.register("weighted")
@dataclass(frozen=True)
class WeightedReconstructor(SVDReconstructor):
    """:class:`SVDReconstructor` on rows weighted by 1 / slope noise std."""

    noise_weighted: ClassVar[bool] = True


@RECONSTRUCTORS.register("mmse")
@dataclass(frozen=True)
class MMSEReconstructor:
    """``(H^T Cn^-1 H + Cphi^-1)^-1 H^T Cn^-1`` with the open-loop KL variances."""

    noise_weighted: ClassVar[bool] = True
    least_squares: ClassVar[bool] = False
    type_name: ClassVar[str]

    @classmethod
    def from_config(cls, config: SimulationConfig) -> MMSEReconstructor:
        # the SVD keys do not apply; an impossible truncation is still refused (as before)
        SVDReconstructor.from_config(config)
        return cls()

    def control_matrix(
        self,
        interaction: np.ndarray,
        noise_variance: Callable[[], np.ndarray],
        mode_variance_nm2: Callable[[], np.ndarray],
    ) -> ControlMatrix:
        return mmse_control_matrix(interaction, noise_variance(), mode_variance_nm2())
