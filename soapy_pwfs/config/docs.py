"""Generate docs/configuration.md from the schema: ``python -m soapy_pwfs.config.docs``."""

from __future__ import annotations

import dataclasses
import inspect
import math
import typing

from soapy_pwfs.config.registry import REGISTRIES
from soapy_pwfs.config.schema import SimulationConfig


def _default(f: dataclasses.Field) -> str:
    if f.default is not dataclasses.MISSING:
        value = f.default
    elif f.default_factory is not dataclasses.MISSING:
        value = f.default_factory()
    else:
        return ""
    if dataclasses.is_dataclass(value):
        return ""
    if isinstance(value, tuple) and value and dataclasses.is_dataclass(value[0]):
        return "one layer (defaults below)"
    if value is None:
        return "null"
    if isinstance(value, float) and math.isinf(value):
        return ".inf"
    if isinstance(value, tuple):
        return "[" + ", ".join(str(v) for v in value) + "]"
    return str(value).lower() if isinstance(value, bool) else str(value)


def _bounds(meta: typing.Mapping) -> str:
    parts = []
    for key, word in (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<=")):
        if key in meta:
            parts.append(f"{word} {meta[key]}")
    if "choices" in meta:
        parts.append(" / ".join(meta["choices"]))
    if meta.get("filename"):
        parts.append("a file name: no `/`, `\\`, `..` or leading `.`")
    if "registry" in meta:
        # only the package's own members: a plug-in registered in this process is not
        # part of the reference
        parts.append(" / ".join(REGISTRIES[meta["registry"]].names(builtin_only=True)))
    return ", ".join(parts)


def _section_rows(cls: type, prefix: str, out: list[str], skip: tuple[str, ...] = ()) -> None:
    hints = typing.get_type_hints(cls)
    rows, nested, families = [], [], []
    for f in dataclasses.fields(cls):
        if f.name in skip:
            continue
        hint = hints[f.name]
        if "family" in f.metadata:
            families.append((hint, f.metadata["family"], f"{prefix}{f.name}."))
        if dataclasses.is_dataclass(hint):
            nested.append((hint, f"{prefix}{f.name}."))
            continue
        meta = f.metadata
        rows.append(
            f"| `{prefix}{f.name}` | {meta.get('unit', '') or '-'} | `{_default(f)}` | "
            f"{_bounds(meta) or '-'} | {meta.get('doc', '')} |"
        )
        args = typing.get_args(hint)
        if args and dataclasses.is_dataclass(args[0]):
            nested.append((args[0], f"{prefix}{f.name}[]."))
    if rows:
        out += [
            f"## `{prefix.rstrip('.') or 'top level'}`",
            "",
            inspect.cleandoc(cls.__doc__ or ""),
            "",
            "| key | unit | default | allowed | meaning |",
            "|---|---|---|---|---|",
            *rows,
            "",
        ]
    for sub, sub_prefix in nested:
        _section_rows(sub, sub_prefix, out)
        for base, family, family_prefix in families:
            if family_prefix == sub_prefix:
                _member_rows(base, REGISTRIES[family], family_prefix, out)


def _member_rows(base: type, registry, prefix: str, out: list[str]) -> None:
    """One table per member: the keys its ``type`` adds to the shared ones."""
    shared = tuple(f.name for f in dataclasses.fields(base))
    for name in registry.names(builtin_only=True):
        config_cls = registry.get(name).Config
        own = [f for f in dataclasses.fields(config_cls) if f.name not in shared]
        if not own:
            continue
        section: list[str] = []
        _section_rows(config_cls, prefix, section, skip=shared)
        heading = f"## `{prefix.rstrip('.')}` with `type: {name}`"
        out += [heading, *section[1:]]


def configuration_markdown() -> str:
    """The whole configuration reference as Markdown."""
    out = [
        "# Configuration reference",
        "",
        "Generated from `soapy_pwfs/config/schema.py` by `python -m soapy_pwfs.config.docs`;",
        "a test fails when this page and the schema disagree. Keys carry their unit.",
        "Unknown keys, wrong types and out-of-range values are rejected with the key named.",
        "",
    ]
    _section_rows(SimulationConfig, "", out)
    return "\n".join(out).rstrip() + "\n"


if __name__ == "__main__":
    print(configuration_markdown(), end="")
