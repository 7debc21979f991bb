"""soapy_pwfs: a polychromatic pyramid WFS read by an MKID array, in a closed AO loop.

The public face (nothing else is promised): :class:`Pyramid`,
:class:`PolychromaticPyramid`, :class:`MKIDDetector`, :class:`Simulation` and
:func:`load_config` (a configuration checked completely: schema and combinations).
"""

from soapy_pwfs._version import __version__
from soapy_pwfs.assembly import load_config
from soapy_pwfs.detectors.mkid import MKIDDetector
from soapy_pwfs.loop import Simulation
from soapy_pwfs.optics.polychromatic import PolychromaticPyramid
from soapy_pwfs.optics.pyramid import Pyramid

__all__ = [
    "MKIDDetector",
    "PolychromaticPyramid",
    "Pyramid",
    "Simulation",
    "__version__",
    "load_config",
]
