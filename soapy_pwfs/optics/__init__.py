"""Optical models: pupil geometry, FFT backend, pyramid propagation and slopes.

Nothing here imports the configuration layer: every class takes plain parameters so
that users and the Soapy adapter can build sensors without YAML.
"""

from soapy_pwfs.optics.bands import BandModulation, band_modulations
from soapy_pwfs.optics.geometry import PyramidGeometry, circular_pupil, make_geometry
from soapy_pwfs.optics.polychromatic import PolychromaticPyramid
from soapy_pwfs.optics.pyramid import Pyramid, default_modulation_points
from soapy_pwfs.optics.slopes import SlopeComputer, valid_pixel_map

__all__ = [
    "BandModulation",
    "PolychromaticPyramid",
    "Pyramid",
    "PyramidGeometry",
    "SlopeComputer",
    "band_modulations",
    "circular_pupil",
    "default_modulation_points",
    "make_geometry",
    "valid_pixel_map",
]
