"""soapy_pwfs: a polychromatic pyramid WFS read by an MKID array, in a closed AO loop.

The public face (nothing else is promised): :class:`Pyramid`,
:class:`PolychromaticPyramid`, :class:`MKIDDetector`, :class:`Simulation` and
:func:`load_config` (a configuration checked completely: schema and combinations).

They are imported on first use (PEP 562), so that ``import soapy_pwfs`` and the
command line's ``--help`` do not pay for the simulation's imports (numpy, scipy,
aotools: seconds).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from soapy_pwfs._version import __version__

if TYPE_CHECKING:
    from soapy_pwfs.assembly import load_config
    from soapy_pwfs.detectors.mkid import MKIDDetector
    from soapy_pwfs.loop import Simulation
    from soapy_pwfs.optics.polychromatic import PolychromaticPyramid
    from soapy_pwfs.optics.pyramid import Pyramid

#: Public name -> the module that defines it.
_PUBLIC = {
    "MKIDDetector": "soapy_pwfs.detectors.mkid",
    "PolychromaticPyramid": "soapy_pwfs.optics.polychromatic",
    "Pyramid": "soapy_pwfs.optics.pyramid",
    "Simulation": "soapy_pwfs.loop",
    "load_config": "soapy_pwfs.assembly",
}

__all__ = [
    "MKIDDetector",
    "PolychromaticPyramid",
    "Pyramid",
    "Simulation",
    "__version__",
    "load_config",
]


def __getattr__(name: str) -> Any:
    if name in _PUBLIC:
        value = getattr(importlib.import_module(_PUBLIC[name]), name)
        globals()[name] = value  # once: later reads are plain attribute reads
        return value
    raise AttributeError(f"module 'soapy_pwfs' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_PUBLIC))
