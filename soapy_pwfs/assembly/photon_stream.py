"""The photon stream's parts, built from the components by their capabilities.

The loop's :class:`~soapy_pwfs.loop.photon_stream.PhotonStreamSource` runs them; this
module only assembles them: the sensor's optics cut into sub-steps
(:class:`~soapy_pwfs.families.protocols.ModulatedSensorMember`), the detector's dated
read-out (:class:`~soapy_pwfs.families.protocols.PhotonCounter`), the configured frame
builder and, where asked, the photon table. The turbulence is the components' one
atmosphere, read at :attr:`~soapy_pwfs.assembly.plan.Plan.turbulence_step_s`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from soapy_pwfs.assembly.build import Components
from soapy_pwfs.errors import ConfigError
from soapy_pwfs.families.protocols import (
    ModulatedSensorMember,
    PhotonCounter,
    PhotonEvents,
    SubstepOptics,
)
from soapy_pwfs.stream.builders import FrameBuilder, make_frame_builder
from soapy_pwfs.stream.photon_table import PhotonTableWriter


@dataclass
class StreamParts:
    """What the photon stream is made of.

    Attributes
    ----------
    optics : SubstepOptics
        The sensor's images of each sub-step's modulation points.
    events : PhotonEvents
        The detector's dated read-out (dead time carried across sub-steps).
    builder : FrameBuilder
        Events -> frames (fixed exposure, fixed count, sliding window...).
    writer : PhotonTableWriter or None
        The photon table, when ``frame_builder.photon_table_path`` names one.
    n_substeps : int
        Sub-steps per modulation cycle.
    cycle_s : float
        One modulation cycle (a loop frame) [s].
    photons_per_substep : numpy.ndarray
        ``(channel, 1, 1)`` mean photons of each channel per sub-step.
    """

    optics: SubstepOptics
    events: PhotonEvents
    builder: FrameBuilder
    writer: PhotonTableWriter | None
    n_substeps: int
    cycle_s: float
    photons_per_substep: np.ndarray


def build_stream_parts(components: Components) -> StreamParts:
    """The photon stream's parts for ``components`` (whose plan asks for the stream)."""
    c = components
    config = c.config
    fb = config.frame_builder
    wfs, detector = c.plan.wfs, c.detector
    if not isinstance(wfs, ModulatedSensorMember) or not isinstance(detector, PhotonCounter):
        raise ConfigError(
            "frame_builder.type",
            "the photon stream needs a modulated sensor and a photon-counting detector",
        )
    n_substeps = fb.n_substeps
    cycle_s = c.plan.frame_time_s
    shape = detector.shape
    writer = None
    if fb.photon_table_path is not None:
        writer = PhotonTableWriter(
            fb.photon_table_path,
            {
                "sample_period_s": fb.sample_period_us * 1e-6,
                "dead_time_s": detector.dead_time_s,
                "band_centres_nm": detector.band_wavelengths_nm,
                "band_edges_nm": detector.band_edges_nm,
                "detector_shape": np.array(shape),
                "modulation_period_s": cycle_s,
                "n_substeps": n_substeps,
            },
        )
    return StreamParts(
        optics=wfs.substep_optics(c.optics, n_substeps, config.numerics.kernels),
        events=detector.photon_stream(fb.sample_period_us * 1e-6, fb.chunk_photons),
        builder=make_frame_builder(config, shape, detector.n_output_bands),
        writer=writer,
        n_substeps=n_substeps,
        cycle_s=cycle_s,
        photons_per_substep=c.sensor.photons_per_channel[:, None, None] / n_substeps,
    )
