"""The Soapy keys of every registered member, read from its settings dataclass.

Nothing here names a member. A wavefront sensor's or detector's settings (its ``Config``
dataclass, :func:`soapy_pwfs.config.schema.spec`) say per key how Soapy holds it:
under its own name as a plug-in key with the schema's default (no ``soapy`` metadata),
as one of Soapy's own keys (``soapy="amplitude_modulation"``, read always or only when
set), or derived by the plug-in from Soapy's other settings. A member registered
through an entry point runs inside Soapy with no edit of this package.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from soapy_pwfs.config.registry import DETECTORS, WAVEFRONT_SENSORS, Registry

#: Uses of a member key inside Soapy (``soapy_use`` metadata).
USES = ("plugin", "value", "when_set", "derived")

#: Keys of every wavefront-sensor and detector section the plug-in sets itself (the
#: types, the bands), whatever the member.
SHARED = {"wfs": ("type", "wavelengths_nm", "bandwidths_nm"), "detector": ("type",)}

#: Section -> the registry of its members.
FAMILIES: dict[str, Registry] = {"wfs": WAVEFRONT_SENSORS, "detector": DETECTORS}


@dataclass(frozen=True)
class MemberKey:
    """One key of a member's section as the Soapy plug-in reads it.

    Attributes
    ----------
    section : str
        ``wfs`` or ``detector``.
    name : str
        The key in that section (``modulation_arcsec``).
    soapy : str
        The key of a Soapy WFS entry that holds it (``amplitude_modulation``; the same
        name for a plug-in key).
    use : str
        One of :data:`USES`.
    default : object
        The schema's default (the one home of every default).
    doc : str
        Meaning, with the unit.
    is_sequence : bool
        True when the key holds a tuple (a scalar from Soapy becomes one item).
    """

    section: str
    name: str
    soapy: str
    use: str
    default: Any
    doc: str
    is_sequence: bool

    @property
    def our_key(self) -> str:
        """The soapy_pwfs key (``wfs.modulation_arcsec``)."""
        return f"{self.section}.{self.name}"


def _default(f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return None


def member_keys(section: str, config_cls: type) -> tuple[MemberKey, ...]:
    """The Soapy keys of one member's settings dataclass (the shared keys left out)."""
    keys = []
    for f in dataclasses.fields(config_cls):
        if f.name in SHARED[section]:
            continue
        meta = f.metadata
        soapy = meta.get("soapy", f.name)
        use = meta.get("soapy_use", "value" if "soapy" in meta else "plugin")
        if use not in USES:
            raise ValueError(f"{config_cls.__name__}.{f.name}: soapy_use must be one of {USES}")
        unit = f" [{meta['unit']}]" if meta.get("unit") else ""
        keys.append(
            MemberKey(
                section,
                f.name,
                soapy,
                use,
                _default(f),
                f"{meta.get('doc', '')}{unit}",
                "tuple" in str(f.type),
            )
        )
    return tuple(keys)


def keys_of_member(section: str, name: str) -> tuple[MemberKey, ...]:
    """The Soapy keys of the member ``name`` of ``section``'s family."""
    return member_keys(section, FAMILIES[section].get(name).Config)


def all_member_keys() -> tuple[MemberKey, ...]:
    """The Soapy keys of every registered wavefront sensor and detector."""
    return tuple(
        key
        for section, registry in FAMILIES.items()
        for _, member in registry
        for key in member_keys(section, member.Config)
    )


def plugin_key_names() -> dict[str, MemberKey]:
    """Plug-in keys (``use == "plugin"``) of every registered member, by name (the
    first member's where two share a name: the same meaning under one name)."""
    out: dict[str, MemberKey] = {}
    for key in all_member_keys():
        if key.use == "plugin":
            out.setdefault(key.soapy, key)
    return out


def soapy_wfs_types() -> dict[str, str]:
    """Soapy class name -> the wavefront-sensor member it runs (every registered one)."""
    return {WAVEFRONT_SENSORS.soapy_name(name): name for name, _ in WAVEFRONT_SENSORS}
