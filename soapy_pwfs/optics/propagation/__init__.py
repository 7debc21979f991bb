"""Propagation methods of the pyramid model, one module each, sharing one layout.

:class:`~soapy_pwfs.optics.pyramid.PyramidPropagator` picks a method from
:data:`METHODS`; each takes ``(layout, backend, kernels, chunk_bytes)`` and provides
``propagate(opd, bin_factor)`` (:class:`Propagation`).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from soapy_pwfs.optics.propagation.direct import DirectPropagation
from soapy_pwfs.optics.propagation.layout import PropagationLayout
from soapy_pwfs.optics.propagation.separable import SeparablePropagation
from soapy_pwfs.optics.propagation.shifted_mask import ShiftedMaskPropagation


class Propagation(Protocol):
    """What a propagation method provides."""

    #: True when :meth:`propagate` returns images already binned by ``bin_factor``.
    binned_while_accumulating: bool

    def propagate(
        self, opd: np.ndarray, bin_factor: int = 1, per_point: bool = False
    ) -> np.ndarray:
        """Sum over modulation points of ``|pupil field|^2`` for a stack of OPDs (nm),
        (N * band, side, side), before normalisation; ``per_point``: every point's
        own, (N * points, side, side), points in the layout's order."""
        ...


#: Propagation method of each ``method`` name.
METHODS: dict[str, type] = {
    "separable": SeparablePropagation,
    "shifted_mask": ShiftedMaskPropagation,
    "direct": DirectPropagation,
}

__all__ = [
    "METHODS",
    "DirectPropagation",
    "Propagation",
    "PropagationLayout",
    "SeparablePropagation",
    "ShiftedMaskPropagation",
]
