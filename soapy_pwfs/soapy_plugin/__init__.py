"""Soapy adapter: the polychromatic MKID pyramid as a WFS class inside real Soapy runs.

This is the only package of soapy_pwfs that imports ``soapy`` (tested against soapy
0.15.0). It adds no optics of its own. It is a translation table
(:mod:`~soapy_pwfs.soapy_plugin.translation`): each Soapy WFS entry of our type becomes
a soapy_pwfs configuration, resolved into the same plan and built by the same builders
as soapy_pwfs's own loop (:mod:`soapy_pwfs.assembly`): the
:class:`~soapy_pwfs.optics.polychromatic.PolychromaticPyramid`, the detector of
``detector``, the band reduction of ``scheme`` and the slopes of
:class:`~soapy_pwfs.families.sensor.PolychromaticSensor`. Soapy keeps everything else:
atmosphere, line of sight, DM, reconstructor, science camera and loop.

Soapy facts this adapter relies on (read in soapy 0.15.0):

- ``Sim.aoinit`` resolves a WFS class with ``getattr(soapy.wfs, type)``; a dotted
  ``type`` fails, and the ``loadModule`` route is broken by a typo
  (``self.config.wfsss``), which surfaces as "No WFS of type X found". :func:`register`
  therefore adds the classes to ``soapy.wfs``.
- ``WfsConfig`` reads only keys listed in its class attribute ``optionalParams`` and
  silently drops the rest (the raw mapping stays in ``config.configDict``).
  :func:`register` declares the plug-in keys there and checks the raw mapping of each
  WFS of our type, so a misspelt key is an error naming it.
- A WFS frame receives ``los.phase`` in radians at the WFS ``wavelength``
  (``phs2Rad = 2 pi / (wavelength_m * 1e9)``); screens and DM shapes are nm, so the
  optical path is ``phase / phs2Rad`` nm whatever ``wavelength`` says.
- The interaction matrix is ``-frame(None, phase_correction=dm_shape, iMatFrame=True)``
  with ``photonNoise`` switched off by the WFS base class for those frames; the loop gain
  lives in the DM section and the MVM reconstructor conditions with the
  Reconstructor's ``svdConditioning`` (``numpy.linalg.pinv`` rcond, relative to the
  largest singular value).
"""

from __future__ import annotations

try:
    import soapy
    import soapy.wfs
    from soapy import confParse
except ImportError as _exc:  # pragma: no cover - exercised only without soapy
    raise ImportError(
        "soapy_pwfs.soapy_plugin needs soapy 0.15 (and astropy): "
        'pip install -e ".[soapy]" installs it with its GUI; the lean route is '
        "'pip install -e \".[test]\" && pip install --no-deps soapy==0.15.0' "
        "(see docs/soapy.md)"
    ) from _exc

from soapy_pwfs.soapy_plugin.keys import (
    PLUGIN_KEYS,
    PLUGIN_SCHEMES,
    PluginKey,
    SoapyPluginError,
    check_wfs_keys,
    plugin_keys,
    plugin_settings,
)
from soapy_pwfs.soapy_plugin.reconstructors import MemberReconstructor, reconstructor_classes
from soapy_pwfs.soapy_plugin.registration import SOAPY_VERSION_TESTED, register, unregister
from soapy_pwfs.soapy_plugin.running import (
    SoapyRunResult,
    apply_overrides,
    conditioning_for_count,
    load_sim,
    removed_by_conditioning,
    run_soapy,
)
from soapy_pwfs.soapy_plugin.translation import TRANSLATION, translation
from soapy_pwfs.soapy_plugin.wfs import (
    MemberWFS,
    MonochromaticPyramid,
    PolychromaticPyramid,
    Pyramid,
    wfs_classes,
)

__all__ = [
    "PLUGIN_KEYS",
    "PLUGIN_SCHEMES",
    "SOAPY_VERSION_TESTED",
    "TRANSLATION",
    "MemberReconstructor",
    "MemberWFS",
    "MonochromaticPyramid",
    "PluginKey",
    "PolychromaticPyramid",
    "Pyramid",
    "SoapyPluginError",
    "SoapyRunResult",
    "apply_overrides",
    "check_wfs_keys",
    "conditioning_for_count",
    "confParse",
    "load_sim",
    "plugin_keys",
    "plugin_settings",
    "reconstructor_classes",
    "register",
    "removed_by_conditioning",
    "run_soapy",
    "soapy",
    "translation",
    "unregister",
    "wfs_classes",
]
