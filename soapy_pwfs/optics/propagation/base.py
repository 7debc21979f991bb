"""What every propagation method holds: the shared layout and its numerical tools."""

from __future__ import annotations

from soapy_pwfs.optics.fft import FFTBackend
from soapy_pwfs.optics.kernels import KernelSet
from soapy_pwfs.optics.propagation.layout import PropagationLayout


class PropagationMethod:
    """Base of the methods in :data:`~soapy_pwfs.optics.propagation.METHODS`.

    Parameters
    ----------
    layout : PropagationLayout
        Shared grids, pupil, bands and points.
    backend : FFTBackend
        FFT plans and precision (the direct method keeps NumPy double precision).
    kernels : KernelSet
        Field writing, mask filling and accumulation loops.
    chunk_bytes : int
        FFT buffer per batched transform, bytes (unused by one-point-at-a-time methods).
    """

    #: True when ``propagate`` returns images already binned by ``bin_factor``.
    binned_while_accumulating = False

    def __init__(
        self,
        layout: PropagationLayout,
        backend: FFTBackend,
        kernels: KernelSet,
        chunk_bytes: int,
    ) -> None:
        self.layout = layout
        self.backend = backend
        self.kernels = kernels
        self.chunk_bytes = chunk_bytes
