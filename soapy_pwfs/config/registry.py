"""Registries of component families: a config ``type`` name -> the class that owns it.

A family (wavefront sensor, detector, band reduction, reconstructor) maps the name a
YAML file gives (``wfs.type``, ``detector.type``, ``control.band_reduction``,
``control.reconstructor``) to a member class. A member owns its settings (a frozen
dataclass), checks them with errors naming the exact YAML key, and builds its component;
the assembly (:mod:`soapy_pwfs.assembly`) only resolves and assembles what the members
return.

The registries live in the configuration layer because the loader must know each
member's settings dataclass to read a family section; the members themselves live
above it (:mod:`soapy_pwfs.families`) and are imported by name, on first use, so that
nothing here imports upwards.

Adding a member is one module with a ``@REGISTRY.register("name")`` class, declared as
an entry point of the group :data:`ENTRY_POINT_GROUP` (``soapy_pwfs.members``) by the
distribution that ships it: the package's own members are declared so in its
``pyproject.toml`` (and listed in :data:`BUILTIN_MEMBERS`, which a source tree run
without its metadata still finds); another package's members are found the same way,
with no edit of this one (docs/design.md, "Adding a member").
"""

from __future__ import annotations

import difflib
import importlib
import importlib.metadata
import threading
from collections.abc import Callable, Iterator
from typing import Any, TypeVar

from soapy_pwfs.errors import ConfigError

T = TypeVar("T", bound=type)

#: Modules whose import registers the package's own members (imported on first use,
#: so that ``config.schema`` and the members can import each other's names lazily).
BUILTIN_MEMBERS = (
    "soapy_pwfs.families.pyramid",
    "soapy_pwfs.families.mkid",
    "soapy_pwfs.families.ccd",
    "soapy_pwfs.families.emccd",
    "soapy_pwfs.families.eapd",
    "soapy_pwfs.families.cmos",
    "soapy_pwfs.families.band_reductions",
    "soapy_pwfs.families.reconstructors",
)

#: The entry-point group through which a distribution declares member modules.
ENTRY_POINT_GROUP = "soapy_pwfs.members"

_loaded = False
# Reentrant: a member's import may itself ask for the registries.
_loading = threading.RLock()
#: Entry points whose import failed: name -> why (named when a configuration asks
#: for a member that is not registered).
_failed: dict[str, str] = {}


def member_entry_points() -> list[importlib.metadata.EntryPoint]:
    """The installed entry points of :data:`ENTRY_POINT_GROUP`, sorted by name (the
    registration order, hence ``info``'s, does not depend on the file system)."""
    return sorted(importlib.metadata.entry_points(group=ENTRY_POINT_GROUP), key=lambda ep: ep.name)


def load_builtin_members() -> None:
    """Import every member module once: the package's own, then each declared by an
    installed distribution's entry point (each registers itself on import).

    A third-party module that fails to import is recorded, not raised: runs that do not
    name its members go on, and a configuration that names one is told why it is absent.
    """
    global _loaded
    if _loaded:
        return
    with _loading:
        if _loaded:
            return
        for name in BUILTIN_MEMBERS:
            importlib.import_module(name)
        for entry in member_entry_points():
            if entry.value in BUILTIN_MEMBERS:
                continue
            try:
                entry.load()
            except Exception as exc:  # any error of foreign code: reported on use
                _failed[entry.name] = f"{entry.value}: {type(exc).__name__}: {exc}"
        _loaded = True


def failed_entry_points() -> dict[str, str]:
    """Entry points of :data:`ENTRY_POINT_GROUP` whose import failed, with why."""
    load_builtin_members()
    return dict(_failed)


class Registry:
    """Name -> member class of one component family.

    Parameters
    ----------
    family : str
        What the members are, for messages ("detector").
    key : str
        The YAML key that names a member (``detector.type``).
    """

    def __init__(self, family: str, key: str, soapy_prefix: str = "") -> None:
        self.family = family
        self.key = key
        #: Put before a member's CamelCase name inside Soapy (where Soapy's own classes
        #: of the family could share it).
        self.soapy_prefix = soapy_prefix
        self._members: dict[str, type] = {}
        self._builtin: set[str] = set()
        self._soapy_names: dict[str, str] = {}

    def register(self, name: str, soapy: str | None = None) -> Callable[[T], T]:
        """Class decorator: make ``cls`` the member called ``name``.

        The class gets ``type_name = name``; a ``Config`` dataclass attribute, where
        the family has one, is told its member name (for foreign-key messages).
        ``soapy``: the class name the Soapy plug-in gives it inside Soapy (default
        :meth:`soapy_name`'s rule).
        """

        def decorate(cls: T) -> T:
            if name in self._members and self._members[name] is not cls:
                raise ValueError(f"{self.family} type {name!r} is already registered")
            cls.type_name = name
            config_cls = getattr(cls, "Config", None)
            if config_cls is not None:
                config_cls.member_registry = self
                config_cls.member_name = name
            self._members[name] = cls
            if soapy is not None:
                self._soapy_names[name] = soapy
            if cls.__module__ in BUILTIN_MEMBERS:
                self._builtin.add(name)
            return cls

        return decorate

    def unregister(self, name: str) -> None:
        """Remove a member (tests that register a temporary one)."""
        self._members.pop(name, None)
        self._builtin.discard(name)
        self._soapy_names.pop(name, None)

    def soapy_name(self, name: str) -> str:
        """The class name of member ``name`` inside Soapy: the one it registered with,
        else its name in CamelCase (``toy_phase_contrast`` -> ``ToyPhaseContrast``)
        after the family's :attr:`soapy_prefix`."""
        if name in self._soapy_names:
            return self._soapy_names[name]
        return self.soapy_prefix + "".join(part.capitalize() for part in name.split("_"))

    def names(self, builtin_only: bool = False) -> tuple[str, ...]:
        """Registered member names, in registration order."""
        load_builtin_members()
        return tuple(n for n in self._members if not builtin_only or n in self._builtin)

    def __contains__(self, name: object) -> bool:
        load_builtin_members()
        return name in self._members

    def __iter__(self) -> Iterator[tuple[str, type]]:
        load_builtin_members()
        return iter(list(self._members.items()))

    def get(self, name: Any, key: str | None = None) -> type:
        """The member called ``name``, or a :class:`ConfigError` on ``key``."""
        load_builtin_members()
        if isinstance(name, str) and name in self._members:
            return self._members[name]
        choices = list(self._members)
        close = difflib.get_close_matches(str(name), choices, n=1)
        hint = f"; did you mean '{close[0]}'?" if close else ""
        if _failed:
            hint += "; entry points that failed to import: " + "; ".join(
                f"{n} ({why})" for n, why in sorted(_failed.items())
            )
        raise ConfigError(key or self.key, f"must be one of {choices} (got {name!r}){hint}")


WAVEFRONT_SENSORS = Registry("wavefront sensor", "wfs.type")
DETECTORS = Registry("detector", "detector.type")
BAND_REDUCTIONS = Registry("band reduction", "control.band_reduction")
RECONSTRUCTORS = Registry("reconstructor", "control.reconstructor", soapy_prefix="Pwfs")

#: YAML family name (schema metadata ``family=`` / ``registry=``) -> registry.
REGISTRIES = {
    "wfs": WAVEFRONT_SENSORS,
    "detector": DETECTORS,
    "band_reduction": BAND_REDUCTIONS,
    "reconstructor": RECONSTRUCTORS,
}
