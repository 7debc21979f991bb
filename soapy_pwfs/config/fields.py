"""A schema field: its default, meaning, unit, bounds and Soapy alias (:func:`spec`)."""

from __future__ import annotations

from dataclasses import field
from typing import Any


def spec(default: Any, doc: str, unit: str = "", **bounds: Any) -> Any:
    """A dataclass field with documentation, unit and validation bounds.

    ``since=N`` (N > 1) marks a key added in schema revision N: a run that leaves it
    at ``default`` keeps the fingerprint it had before the key existed.

    In a member's settings (a ``wfs`` or ``detector`` type), ``soapy="name"`` names the
    key of a Soapy WFS entry that holds the value, and ``soapy_use`` how the Soapy
    plug-in reads it: ``value`` (Soapy's key and value, Soapy's default when absent; the
    default use with ``soapy``), ``when_set`` (Soapy's key, only when the Soapy
    configuration sets it: this default otherwise) or ``derived`` (set by the plug-in
    from Soapy's other settings; an error on this key is named on ``name``). Without
    ``soapy`` the plug-in offers the key under its own name with this default
    (docs/soapy.md).
    """
    meta = {"doc": doc, "unit": unit, **bounds}
    if isinstance(default, (list, tuple)) and not isinstance(default, str):
        value = tuple(default)
        return field(default_factory=lambda: value, metadata=meta)
    return field(default=default, metadata=meta)


def section(factory: Any, doc: str) -> Any:
    """A nested section field."""
    return field(default_factory=factory, metadata={"doc": doc, "unit": "", "section": True})
