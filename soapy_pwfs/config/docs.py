"""Generate docs/configuration.md from the schema: ``python -m soapy_pwfs.config.docs``."""

from __future__ import annotations

import dataclasses
import math
import typing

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
    return ", ".join(parts)


def _section_rows(cls: type, prefix: str, out: list[str]) -> None:
    hints = typing.get_type_hints(cls)
    rows, nested = [], []
    for f in dataclasses.fields(cls):
        hint = hints[f.name]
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
            (cls.__doc__ or "").strip(),
            "",
            "| key | unit | default | allowed | meaning |",
            "|---|---|---|---|---|",
            *rows,
            "",
        ]
    for sub, sub_prefix in nested:
        _section_rows(sub, sub_prefix, out)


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
