"""YAML -> validated, frozen :class:`SimulationConfig`; every error names its key."""

from __future__ import annotations

import dataclasses
import difflib
import math
import re
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from soapy_pwfs.config.checks import check_values
from soapy_pwfs.config.presets import apply_detector_preset
from soapy_pwfs.config.registry import REGISTRIES
from soapy_pwfs.config.schema import SimulationConfig
from soapy_pwfs.config.strict_yaml import MAX_TEXT_BYTES, load_text, short_repr
from soapy_pwfs.errors import ConfigError


def _type_hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _all_keys(cls: type, prefix: str = "") -> list[str]:
    keys = []
    hints = _type_hints(cls)
    for f in dataclasses.fields(cls):
        key = f"{prefix}{f.name}"
        keys.append(key)
        if "family" in f.metadata:
            for _, member in REGISTRIES[f.metadata["family"]]:
                keys += [k for k in _all_keys(member.Config, key + ".") if k not in keys]
        elif dataclasses.is_dataclass(hints[f.name]):
            keys += _all_keys(hints[f.name], key + ".")
    return keys


def _family_config(key: str, value: Mapping[str, Any], meta: Mapping[str, Any], base: type) -> type:
    """The settings dataclass of the member that ``value["type"]`` names."""
    registry = REGISTRIES[meta["family"]]
    default = dataclasses.fields(base)[0].default  # ``type`` comes first
    name = value.get("type", default)
    return registry.get(name, f"{key}.type").Config


def _foreign_key(cls: type, name: str, value: Any, prefix: str) -> bool:
    """For a family member's settings: True to skip a sibling member's key at its default.

    Raises ConfigError for a sibling's key holding another value, naming both types.
    """
    registry = getattr(cls, "member_registry", None)
    if registry is None:
        return False
    for other, member in registry:
        if other == cls.member_name:
            continue
        fields = {f.name: f for f in dataclasses.fields(member.Config)}
        if name in fields:
            f = fields[name]
            default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
            if value == default or (isinstance(default, tuple) and [value] == list(default)):
                return True
            raise ConfigError(
                f"{prefix}{name}",
                f"is a key of {prefix}type: {other}, which {prefix}type: {cls.member_name} "
                f"does not use: remove it or set {prefix}type: {other}",
            )
    return False


def _suggest(name: str, cls: type, prefix: str) -> str:
    local = [f.name for f in dataclasses.fields(cls)]
    close = difflib.get_close_matches(name, local, n=1, cutoff=0.5)
    if close:
        return f"did you mean '{prefix}{close[0]}'?"
    # The key may exist in another section, or carry another unit suffix.
    everywhere = _all_keys(SimulationConfig)
    leaves = {k.rsplit(".", 1)[-1]: k for k in everywhere}
    close = difflib.get_close_matches(name, list(leaves), n=1, cutoff=0.6)
    if close:
        return f"did you mean '{leaves[close[0]]}'?"
    stem = name.split("_")[0]
    related = [f for f in local if f.split("_")[0] == stem]
    if related:
        return f"keys of this section starting with '{stem}': {', '.join(related)}"
    return f"valid keys: {', '.join(local)}"


def _describe(value: Any) -> str:
    return f"{short_repr(value)} ({type(value).__name__})"


#: Largest magnitude of an integer key: what numpy's int64 holds.
INT_LIMIT = 2**63 - 1


def _field_default(f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return dataclasses.MISSING


def _infinity_allowed(f: dataclasses.Field) -> bool:
    """A float key may be infinite only where its default is (``resolving_power: .inf``)."""
    default = _field_default(f)
    values = default if isinstance(default, tuple) else (default,)
    return any(isinstance(v, float) and math.isinf(v) for v in values)


#: Longest ``name`` (characters): room for ``_seedN`` and the staging suffixes.
MAX_NAME_CHARS = 200
#: ... and bytes: a file-name component is at most 255 bytes (NAME_MAX) on common file
#: systems, and the run folder adds ``_seedN`` and a staging suffix.
MAX_NAME_BYTES = 200


def file_name_problem(name: str) -> str | None:
    """Why ``name`` cannot be one file-name component under an output folder, or None.

    Refused: empty, path separators, ``..`` (a way out of ``runs/``), a leading ``.``
    (hidden, and the package's staging names start so), control characters.
    """
    if not name:
        return "must not be empty"
    if "/" in name or "\\" in name:
        return "must not contain a path separator"
    if ".." in name:
        return "must not contain '..'"
    if name.startswith("."):
        return "must not start with '.'"
    if any(ord(c) < 32 or ord(c) == 127 for c in name):
        return "must not contain control characters"
    if len(name) > MAX_NAME_CHARS:
        return f"must be at most {MAX_NAME_CHARS} characters"
    if len(name.encode("utf-8")) > MAX_NAME_BYTES:  # file systems count bytes (NAME_MAX)
        return (
            f"must be at most {MAX_NAME_BYTES} bytes in UTF-8 (got "
            f"{len(name.encode('utf-8'))}: non-ASCII letters take 2-4 bytes each)"
        )
    return None


def _check_bounds(key: str, value: Any, meta: Mapping[str, Any]) -> None:
    unit = f" {meta['unit']}" if meta.get("unit") else ""
    if "choices" in meta and value not in meta["choices"]:
        close = difflib.get_close_matches(str(value)[:100], meta["choices"], n=1)
        hint = f"; did you mean '{close[0]}'?" if close else ""
        raise ConfigError(
            key, f"must be one of {list(meta['choices'])} (got {short_repr(value)}){hint}"
        )
    if "registry" in meta:
        REGISTRIES[meta["registry"]].get(value, key)
    if meta.get("filename") and isinstance(value, str):
        problem = file_name_problem(value)
        if problem:
            raise ConfigError(
                key,
                f"{problem} (got {short_repr(value)}): it names a folder under runs/; use "
                "letters, digits, '-', '_' and '.'",
            )
    if isinstance(value, float) and math.isnan(value):
        raise ConfigError(key, "must be a number (got NaN)")
    for op, test, word in (
        ("gt", lambda v, b: v > b, ">"),
        ("ge", lambda v, b: v >= b, ">="),
        ("lt", lambda v, b: v < b, "<"),
        ("le", lambda v, b: v <= b, "<="),
    ):
        if op in meta and isinstance(value, (int, float)) and not test(value, meta[op]):
            raise ConfigError(key, f"must be {word} {meta[op]}{unit} (got {short_repr(value)})")


def _coerce(
    key: str, value: Any, hint: Any, meta: Mapping[str, Any], allow_inf: bool = False
) -> Any:
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        non_none = [a for a in args if a is not type(None)]
        return _coerce(key, value, non_none[0], meta, allow_inf)
    if dataclasses.is_dataclass(hint):
        if not isinstance(value, Mapping):
            raise ConfigError(key, f"must be a mapping of keys (got {_describe(value)})")
        if "family" in meta:
            hint = _family_config(key, value, meta, hint)
        return build_section(hint, value, key + ".")
    if origin is tuple:
        item = args[0]
        items = value if isinstance(value, (list, tuple)) else [value]
        if dataclasses.is_dataclass(item) and not isinstance(value, (list, tuple)):
            raise ConfigError(key, "must be a list of mappings")
        if not items:
            raise ConfigError(key, "must not be empty")
        return tuple(_coerce(f"{key}[{i}]", v, item, meta, allow_inf) for i, v in enumerate(items))
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(key, f"must be true or false (got {_describe(value)})")
        return value
    if hint in (int, float):
        value = number_from_text(value)
    if hint is int:
        value = coerce_integer(key, value)
    elif hint is float:
        if isinstance(value, str) and value.strip().lower() in ("inf", "+inf", "infinity"):
            value = math.inf
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            unit = meta.get("unit")
            hint_unit = f" in {unit} (the unit is in the key name)" if unit else ""
            raise ConfigError(key, f"must be a number{hint_unit} (got {_describe(value)})")
        try:
            value = float(value)
        except OverflowError:  # an int beyond float range (10**400 written out)
            raise ConfigError(
                key, f"is too large to be a number (got {short_repr(value)})"
            ) from None
        if math.isinf(value) and not allow_inf:
            raise ConfigError(key, f"must be finite ({_not_finite(value)})")
    elif hint is str:
        if not isinstance(value, str):
            raise ConfigError(key, f"must be a string (got {_describe(value)})")
    _check_bounds(key, value, meta)
    return value


def _not_finite(value: float) -> str:
    if math.isnan(value):
        return "got NaN"
    return f"got {value}; numbers beyond 1.8e308, such as 1e400, read as infinity"


def coerce_integer(key: str, value: Any) -> int:
    """An integer key's value: an int, or a float holding a whole number.

    Raises
    ------
    ConfigError
        Naming ``key``: not a number, not whole, NaN, infinite or beyond int64.
    """
    value = number_from_text(value)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(key, f"must be an integer (got {_describe(value)})")
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(key, f"must be a finite integer ({_not_finite(value)})")
    if value != int(value):
        raise ConfigError(key, f"must be an integer (got {_describe(value)})")
    if abs(int(value)) > INT_LIMIT:
        raise ConfigError(key, f"is out of range (got {short_repr(value)}; at most {INT_LIMIT})")
    return int(value)


def build_section(cls: type, data: Mapping[str, Any], prefix: str = "") -> Any:
    hints = _type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    skipped = set()
    for name, value in data.items():
        if name not in fields:
            if _foreign_key(cls, str(name), value, prefix):
                skipped.add(name)
                continue
            shown = str(name) if len(str(name)) <= 80 else short_repr(str(name))
            raise ConfigError(
                f"{prefix}{shown}", f"unknown key; {_suggest(str(name)[:100], cls, prefix)}"
            )
    kwargs = {}
    for name, value in data.items():
        if name in skipped:
            continue
        f = fields[name]
        kwargs[name] = _coerce(
            f"{prefix}{name}", value, hints[name], f.metadata, _infinity_allowed(f)
        )
    return cls(**kwargs)


def config_from_dict(data: Mapping[str, Any] | None) -> SimulationConfig:
    """Build a configuration from a nested mapping, checking every key and value.

    Types, units, bounds, choices, per-band lengths and the checks that need values only
    (:func:`~soapy_pwfs.config.checks.check_values`). What needs the physics (sampling,
    modulation field of view, the families' combinations) is checked when the
    configuration is resolved (:func:`soapy_pwfs.assembly.resolve`, which
    :func:`soapy_pwfs.load_config` and every command call).

    Raises
    ------
    ConfigError
        Naming the first offending key.
    """
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ConfigError("", "the configuration must be a mapping of sections")
    data = apply_detector_preset(apply_profile(data))
    config = build_section(SimulationConfig, _scheme_from_parts(data))
    config = broadcast_per_band(config)
    check_values(config)
    return config


def _scheme_from_parts(data: Mapping[str, Any]) -> Mapping[str, Any]:
    """``control.scheme`` left out beside a band reduction or reconstructor: no scheme.

    Otherwise its default (``combined``) would contradict, say, ``reconstructor: mmse``.
    """
    control = data.get("control")
    if not isinstance(control, Mapping) or "scheme" in control:
        return data
    if control.get("band_reduction") is None and control.get("reconstructor") is None:
        return data
    return {**data, "control": {**control, "scheme": None}}


def broadcast_per_band(config: SimulationConfig) -> SimulationConfig:
    """Repeat every one-value ``per_band`` list to one value per band.

    The one place "one value or one per band" is resolved: code downstream sees one
    value per ``wfs.wavelengths_nm``.

    Raises
    ------
    ConfigError
        Naming a list with neither one value nor one per band.
    """
    n_bands = len(config.wfs.wavelengths_nm)

    def fill(section: Any, prefix: str) -> Any:
        changes = {}
        for f in dataclasses.fields(section):
            value = getattr(section, f.name)
            if f.metadata.get("section"):
                sub = fill(value, f"{prefix}{f.name}.")
                if sub is not value:
                    changes[f.name] = sub
            elif f.metadata.get("per_band") and value is not None and len(value) != n_bands:
                if len(value) != 1:
                    raise ConfigError(
                        f"{prefix}{f.name}",
                        f"needs 1 value or one per band ({n_bands} bands), got {len(value)}",
                    )
                changes[f.name] = value * n_bands
        return dataclasses.replace(section, **changes) if changes else section

    return fill(config, "")


def apply_profile(data: Mapping[str, Any]) -> Mapping[str, Any]:
    """Fill the keys of the chosen ``numerics.profile`` that ``data`` leaves unset.

    An unknown profile name is left for the schema check to report.
    """
    from soapy_pwfs.config.profiles import NUMERICS_PROFILES

    numerics = data.get("numerics")
    name = numerics.get("profile", "default") if isinstance(numerics, Mapping) else "default"
    values = NUMERICS_PROFILES.get(name) if isinstance(name, str) else None
    if not values:
        return data
    out = {k: dict(v) if isinstance(v, Mapping) else v for k, v in data.items()}
    for dotted, value in values.items():
        section, key = dotted.split(".")
        node = out.setdefault(section, {})
        if isinstance(node, dict) and node.get(key) is None:
            node[key] = value
    return out


def load_config(path: str | Path, overrides: Mapping[str, Any] | None = None) -> SimulationConfig:
    """Read a YAML configuration file (checked as :func:`config_from_dict` checks).

    Parameters
    ----------
    path : str or pathlib.Path
        YAML file.
    overrides : mapping, optional
        Dotted keys (``"loop.frames"``) replacing values of the file.
    """
    data = read_config_mapping(path)
    for dotted, value in (overrides or {}).items():
        apply_override(data, dotted, value)
    return config_from_dict(data)


def read_config_mapping(path: str | Path) -> dict:
    """The YAML mapping of a configuration file, or a one-line ConfigError.

    Refuses (naming the file) a missing path, a directory, a file over
    :data:`~soapy_pwfs.config.strict_yaml.MAX_TEXT_BYTES`, a binary or non-UTF-8 file,
    invalid YAML, a key or section given twice, aliases that expand beyond bounds
    (:mod:`soapy_pwfs.config.strict_yaml`), and YAML whose top level is not a mapping
    of sections.
    """
    path = Path(path)
    if not path.exists():
        raise ConfigError("", f"configuration file {path} does not exist")
    if path.is_dir():
        raise ConfigError("", f"configuration file {path} is a directory, not a YAML file")
    try:
        size = path.stat().st_size
        if size > MAX_TEXT_BYTES:  # refused before a byte is read or parsed
            raise ConfigError(
                "",
                f"{path} is {size / 2**20:.1f} MiB; a configuration is at most "
                f"{MAX_TEXT_BYTES / 2**20:.0f} MiB (shipped ones are a few kB): is this the "
                "right file?",
            )
        raw = path.read_bytes()
    except OSError as exc:
        raise ConfigError("", f"cannot read {path}: {exc.strerror or exc}") from None
    if b"\x00" in raw:
        raise ConfigError("", f"{path} is a binary file, not a YAML configuration")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(
            "", f"{path} is not UTF-8 text (byte {exc.start}); save it as UTF-8"
        ) from None
    data = load_text(text, str(path))
    if data is None:  # a file cut to nothing (a full disk) must not run as the defaults
        raise ConfigError(
            "",
            f"{path} holds no YAML document (empty, or comments only); write at least one "
            "key (e.g. 'name: my_run') to run the defaults",
        )
    if not isinstance(data, Mapping):
        raise ConfigError(
            "",
            f"{path} must be a mapping of sections (telescope:, wfs:, ...), "
            f"got a YAML {type(data).__name__}",
        )
    return dict(data)


_NUMBER = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?")


def number_from_text(value: Any) -> Any:
    """YAML 1.1 reads ``1e-6`` (no dot) as a string: take such text as the number."""
    if isinstance(value, str) and _NUMBER.fullmatch(value.strip()):
        return float(value)
    return value


def apply_override(data: dict, dotted: str, value: Any) -> None:
    """Set ``data[a][b] = value`` for ``dotted = "a.b"`` (creating sections)."""
    parts = dotted.split(".")
    node = data
    if not all(parts):
        raise ConfigError(dotted, "an override key must look like section.key (no empty part)")
    for part in parts[:-1]:
        if node.get(part) is None:  # an empty section in the YAML ("loop:")
            node[part] = {}
        node = node[part]
        if not isinstance(node, dict):
            raise ConfigError(dotted, f"'{part}' is not a section")
    node[parts[-1]] = value


def config_to_dict(config: Any) -> Any:
    """Plain nested dict/list form of a configuration (YAML-safe; inf stays inf)."""
    if dataclasses.is_dataclass(config):
        return {f.name: config_to_dict(getattr(config, f.name)) for f in dataclasses.fields(config)}
    if isinstance(config, tuple):
        return [config_to_dict(v) for v in config]
    return config


def _is_default(f: dataclasses.Field, value: Any) -> bool:
    """``value`` is the field's default, or (``per_band``) its one value repeated per band."""
    default = _field_default(f)
    if value == default:
        return True
    return bool(
        f.metadata.get("per_band")
        and isinstance(value, tuple)
        and isinstance(default, tuple)
        and len(default) == 1
        and all(v == default[0] for v in value)
    )


def fingerprint_dict(config: Any) -> Any:
    """The canonical form a run's fingerprint hashes: :func:`config_to_dict` without
    the keys added after the first campaign (``since`` in the schema) that hold their
    default.

    So adding a key at a neutral default leaves every stored run valid: a run that does
    not use the new key hashes to what it hashed to before the key existed.
    """
    if dataclasses.is_dataclass(config):
        out = {}
        for f in dataclasses.fields(config):
            value = getattr(config, f.name)
            if f.metadata.get("since") and _is_default(f, value):
                continue
            out[f.name] = fingerprint_dict(value)
        return out
    if isinstance(config, tuple):
        return [fingerprint_dict(v) for v in config]
    return config


def dump_config(config: SimulationConfig) -> str:
    """YAML text of a resolved configuration (every key, defaults included)."""
    return yaml.safe_dump(config_to_dict(config), sort_keys=False)
