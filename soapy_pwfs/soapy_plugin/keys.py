"""The Soapy WFS keys of the plug-in: declared, checked, read with their defaults."""

from __future__ import annotations

import difflib
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from soapy import confParse

from soapy_pwfs.config.registry import DETECTORS
from soapy_pwfs.config.schema import SimulationConfig
from soapy_pwfs.errors import ConfigError
from soapy_pwfs.soapy_plugin.members import all_member_keys, plugin_key_names, soapy_wfs_types

#: Schemes the adapter offers (``mmse`` is a reconstructor: Soapy's own reconstructor
#: does the reconstruction here).
PLUGIN_SCHEMES = ("single", "summed", "combined", "weighted")


class SoapyPluginError(ConfigError, confParse.ConfigurationError):
    """A Soapy WFS entry of our type is invalid; the message names the key to fix.

    Both a :class:`soapy_pwfs.errors.ConfigError` (our CLI prints it as one line) and a
    ``soapy.confParse.ConfigurationError`` (what Soapy users catch).
    """


@dataclass(frozen=True)
class PluginKey:
    """A key the plug-in adds to Soapy's ``WfsConfig``.

    Attributes
    ----------
    name : str
        YAML key (the name soapy_pwfs's own YAML uses for the same quantity).
    default : object
        Value when the key is absent.
    doc : str
        Meaning, with unit.
    """

    name: str
    default: Any
    doc: str


#: The plug-in's own keys: the bands, the band scheme, the photometry, the noise seed;
#: their defaults are the schema's where they set one of its keys (``photometry_model``
#: and ``wavelengths_nm`` are the plug-in's own: Soapy's photometry, Soapy's wavelength).
#: Each wavefront-sensor and detector type adds its settings' keys
#: (:func:`plugin_keys`, read from the member by :mod:`~soapy_pwfs.soapy_plugin.members`).
#: Soapy's own keys that mean the same thing are used as they are: ``wavelength``,
#: ``nxSubaps``, ``amplitude_modulation`` (arcsec), ``nb_modulation``,
#: ``pupil_separation``, ``detector``, ``GSMag``, ``throughput``, ``photometric_zp``,
#: ``wvlBandWidth``, ``photonNoise``, ``eReadNoise``, ``exposureTime``, ``fftwThreads``,
#: ``fftwFlag``.
def schema_default(key: str) -> Any:
    """The schema's default of a soapy_pwfs key (``control.scheme``): the one home of
    the defaults the plug-in's own keys share."""
    section, _, name = key.rpartition(".")
    owner = getattr(SimulationConfig(), section) if section else SimulationConfig()
    return getattr(owner, name)


PLUGIN_KEYS: tuple[PluginKey, ...] = (
    PluginKey("wavelengths_nm", None, "Band centres, nm, increasing; null: [wavelength]."),
    PluginKey(
        "bandwidths_nm",
        schema_default("wfs.bandwidths_nm"),
        "Band widths for photometry, nm; null: 10 % of centre.",
    ),
    PluginKey(
        "scheme",
        schema_default("control.scheme"),
        "Band scheme: single, summed, combined or weighted.",
    ),
    PluginKey(
        "scheme_band",
        schema_default("control.band"),
        "Band used by the single scheme (0 = shortest).",
    ),
    PluginKey(
        "photometry_model",
        "soapy",
        "soapy (Soapy's photometric_zp per band, as Soapy's own WFSs count photons), or "
        "soapy_pwfs's equal (the paper), stellar or blackbody.",
    ),
    PluginKey(
        "reference_band",
        schema_default("photometry.reference_band"),
        "Standard band of GSMag for the equal model.",
    ),
    PluginKey(
        "temperature_k",
        schema_default("photometry.temperature_k"),
        "Blackbody temperature, K (blackbody model).",
    ),
    PluginKey(
        "photons_per_frame",
        schema_default("photometry.photons_per_frame"),
        "Override: photons per exposure per band.",
    ),
    PluginKey("noise_seed", schema_default("seed"), "Seed of the photon-noise generator."),
)


def plugin_keys() -> tuple[PluginKey, ...]:
    """Every key the plug-in adds to Soapy's ``WfsConfig``: :data:`PLUGIN_KEYS`, then the
    keys of every registered wavefront sensor and detector under their own names."""
    own = {k.name for k in PLUGIN_KEYS}
    members = [
        PluginKey(name, key.default, key.doc)
        for name, key in plugin_key_names().items()
        if name not in own
    ]
    return PLUGIN_KEYS + tuple(members)


def soapy_keys_of_members() -> set[str]:
    """Soapy's own keys that some member reads (``amplitude_modulation``, ``eReadNoise``)."""
    return {k.soapy for k in all_member_keys() if k.use != "plugin"}


#: Soapy keys whose meaning we share but whose Soapy default is not ours: used only
#: when the YAML sets them (value: our default). The members' keys say so themselves.
_SHARED_WITH_OUR_DEFAULT = {"detector": "MKID"}

#: Soapy settings this sensor cannot honour: (key, value that is fine, why).
_UNSUPPORTED = (
    ("lgs", None, "laser guide stars are not modelled by the plug-in"),
    ("GSHeight", 0, "the plug-in senses a natural guide star at infinity"),
    ("propagationMode", "Geometric", "the plug-in needs the geometric phase (los.phase)"),
    ("angleEquivNoise", 0, "use photonNoise: the plug-in draws the detector's own noise"),
    ("extendedObject", None, "extended objects are not modelled by the plug-in"),
)


def _soapy_key_names() -> set[str]:
    names = set(confParse.WfsConfig.requiredParams)
    names.update(p[0] for p in confParse.WfsConfig.optionalParams)
    names.update(confParse.WfsConfig.calculatedParams)
    return names


#: Soapy's name of the one-band alias of the pyramid (``soapy.wfs.Pyramid`` is Soapy's).
MONOCHROMATIC = "MonochromaticPyramid"


def plugin_types() -> tuple[str, ...]:
    """The Soapy WFS types the plug-in adds: one per registered wavefront sensor, and
    the pyramid's one-band alias."""
    return (*soapy_wfs_types(), MONOCHROMATIC)


def check_wfs_keys(raw: Mapping[str, Any], label: str = "WFS") -> None:
    """Raise :class:`SoapyPluginError` for a key neither Soapy nor the plug-in knows.

    Parameters
    ----------
    raw : mapping
        The WFS entry as read from the YAML (``config.configDict["WFS"][n]``).
    label : str
        How to name the entry in the message (``"WFS 0"``).
    """
    known = _soapy_key_names() | {k.name for k in plugin_keys()}
    for key in raw:
        if key not in known:
            close = difflib.get_close_matches(str(key), sorted(known), n=1, cutoff=0.6)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise SoapyPluginError(
                f"{label}.{key}",
                f"unknown key for type {raw.get('type')!r} (Soapy would silently drop it)"
                f"{hint} Keys are listed in docs/soapy.md",
            )


def raw_entry(config_dict: Mapping[str, Any], index: int | None) -> dict[str, Any]:
    """One WFS's raw keys: a YAML entry (index None) or a Python config's lists."""
    if not isinstance(config_dict, Mapping):
        return {}
    if index is None:
        return dict(config_dict)
    out = {}
    for key, value in config_dict.items():
        try:
            out[key] = value[index]
        except (TypeError, IndexError, KeyError):
            out[key] = value
    return out


def raw_wfs(soapy_config, n_wfs: int) -> dict[str, Any]:
    """Raw YAML (or Python-config) keys of WFS ``n_wfs``; empty when not available."""
    config_dict = getattr(soapy_config, "configDict", None)
    if not isinstance(config_dict, Mapping) or "WFS" not in config_dict:
        return {}
    section = config_dict["WFS"]
    if isinstance(section, Mapping) and n_wfs in section and isinstance(section[n_wfs], Mapping):
        return dict(section[n_wfs])
    if isinstance(section, (list, tuple)) and n_wfs < len(section):
        return dict(section[n_wfs])
    if isinstance(section, Mapping):  # Python config: one list per key
        return raw_entry(section, n_wfs)
    return {}


def _soapy_default(name: str) -> Any:
    for key, default in confParse.WfsConfig.optionalParams:
        if key == name:
            return default
    return None


def declared_value(wfs_config, raw: Mapping[str, Any], name: str) -> Any:
    """A plug-in key's value: the ``WfsConfig`` attribute when :func:`register` declared
    it and it was set (``sim.config.wfss[0].dead_time_us = 10`` before ``aoinit``), else
    the raw YAML entry (the ``loadModule`` route, where Soapy dropped the key); None
    when neither sets it."""
    value = getattr(wfs_config, name, None) if name in wfs_config.__dict__ else None
    return raw.get(name) if value is None else value


def soapy_value_when_set(wfs_config, raw: Mapping[str, Any], name: str) -> Any:
    """One of Soapy's own keys, counted as set when the YAML names it or the attribute
    differs from Soapy's default; None otherwise."""
    if name in raw:
        return raw[name]
    value = getattr(wfs_config, name, None)
    return None if value == _soapy_default(name) else value


def plugin_settings(wfs_config, raw: Mapping[str, Any]) -> dict[str, Any]:
    """The plug-in's own settings of one WFS (:data:`PLUGIN_KEYS` and ``detector``),
    defaults applied; the members' keys are read by the translation.

    A detector that sums the bands (its member's ``separates_bands`` is False) has one
    scheme, ``summed``: it is the default there.
    """
    settings: dict[str, Any] = {}
    for key in PLUGIN_KEYS:
        value = declared_value(wfs_config, raw, key.name)
        settings[key.name] = key.default if value is None else value
    for name, ours in _SHARED_WITH_OUR_DEFAULT.items():
        value = soapy_value_when_set(wfs_config, raw, name)
        settings[name] = ours if value is None else value
    scheme_given = raw.get("scheme") is not None or (
        "scheme" in wfs_config.__dict__ and getattr(wfs_config, "scheme", None) is not None
    )
    detector = str(settings["detector"]).lower()
    if not scheme_given and detector in DETECTORS and not DETECTORS.get(detector).separates_bands:
        settings["scheme"] = "summed"
    return settings


def check_unsupported(wfs_config, raw: Mapping[str, Any], label: str) -> None:
    for name, fine, why in _UNSUPPORTED:
        value = raw[name] if name in raw else getattr(wfs_config, name, fine)
        harmless = value == fine or (fine in (None, 0) and value in (None, 0, False))
        if not harmless:
            raise SoapyPluginError(f"{label}.{name}", f"{why} (got {value!r})")
    remove_tt = raw.get("removeTT", False)
    if remove_tt not in (False, "False", None):
        raise SoapyPluginError(
            f"{label}.removeTT", f"not applied by the plug-in: remove it (got {remove_tt!r})"
        )


def as_list(value: Any) -> list:
    """A YAML value as a list (None: empty; a scalar: one item)."""
    if value is None:
        return []
    if isinstance(value, (list, tuple, np.ndarray)):
        return list(value)
    return [value]
