"""Registering the plug-in's classes and keys with Soapy (and undoing it)."""

from __future__ import annotations

import warnings
from typing import Any

import soapy
import soapy.reconstruction
import soapy.wfs
from soapy import confParse

from soapy_pwfs.soapy_plugin.keys import check_wfs_keys, plugin_keys, plugin_types, raw_entry
from soapy_pwfs.soapy_plugin.reconstructors import reconstructor_classes
from soapy_pwfs.soapy_plugin.wfs import wfs_classes

#: Soapy release this adapter was written and tested against.
SOAPY_VERSION_TESTED = "0.15.0"

_REGISTERED: dict[str, Any] = {}


def register() -> None:
    """Make ``type: PolychromaticPyramid`` (and ``MonochromaticPyramid``) work in Soapy YAML.

    Adds a WFS class per registered wavefront sensor to ``soapy.wfs`` (where
    ``Sim.aoinit`` looks them up) and a reconstructor class per registered reconstructor
    to ``soapy.reconstruction`` (``PwfsSvd``, ...), declares :func:`plugin_keys` (the
    plug-in's and every registered member's) in ``soapy.confParse.WfsConfig`` so Soapy
    keeps them, and makes
    Soapy check the raw keys of every WFS entry of our type when the configuration is
    loaded. Call it before ``soapy.Sim(config_file)``. Idempotent; :func:`unregister`
    undoes it.
    """
    if _REGISTERED:
        return
    if getattr(soapy, "__version__", None) != SOAPY_VERSION_TESTED:
        warnings.warn(
            f"soapy_pwfs's Soapy plug-in was tested with soapy {SOAPY_VERSION_TESTED}, "
            f"this is soapy {getattr(soapy, '__version__', '?')}",
            stacklevel=2,
        )
    cls = confParse.WfsConfig
    _REGISTERED["optional"] = list(cls.optionalParams)
    _REGISTERED["allowed"] = list(cls.allowedAttrs)
    _REGISTERED["load"] = cls.loadParams
    names = {p[0] for p in cls.optionalParams}
    for key in plugin_keys():
        if key.name in names:  # a future Soapy key of the same name keeps Soapy's default
            continue
        # Declared with None so "absent" stays visible; our default is applied at init.
        cls.optionalParams.append((key.name, None))
        cls.allowedAttrs.append(key.name)
    original = _REGISTERED["load"]

    def load_params(self, configDict):
        raw = raw_entry(configDict, self.N)
        if raw.get("type") in plugin_types():
            label = "WFS" if self.N is None else f"WFS.{self.N}"
            check_wfs_keys(raw, label)
        return original(self, configDict)

    cls.loadParams = load_params
    _REGISTERED["wfs"] = wfs_classes()
    _REGISTERED["reconstructors"] = {
        name: recon
        for name, recon in reconstructor_classes().items()
        if getattr(soapy.reconstruction, name, None) is None  # never hide Soapy's own
    }
    for name, wfs in _REGISTERED["wfs"].items():
        setattr(soapy.wfs, name, wfs)
    for name, recon in _REGISTERED["reconstructors"].items():
        setattr(soapy.reconstruction, name, recon)


def unregister() -> None:
    """Undo :func:`register` (for tests and for a clean Soapy in the same process)."""
    if not _REGISTERED:
        return
    cls = confParse.WfsConfig
    cls.optionalParams[:] = _REGISTERED["optional"]
    cls.allowedAttrs[:] = _REGISTERED["allowed"]
    cls.loadParams = _REGISTERED["load"]
    for name in _REGISTERED["wfs"]:
        if getattr(soapy.wfs, name, None) is not None:
            delattr(soapy.wfs, name)
    for name in _REGISTERED["reconstructors"]:
        if getattr(soapy.reconstruction, name, None) is not None:
            delattr(soapy.reconstruction, name)
    _REGISTERED.clear()
