"""The shipped configurations: list them, resolve a name to a file, copy one out.

The repository's ``conf/`` folder is their one copy. ``pyproject.toml`` installs it as
the package ``soapy_pwfs._conf`` (a wheel carries it as package data; an editable
install maps the package onto the folder), so :func:`importlib.resources.files` finds
it either way and ``soapy_pwfs run mkid_500_1700`` works after ``pip install
soapy-pwfs`` from any folder.

A shipped configuration's *name* is its path under ``conf/`` without ``.yaml``
(``mkid_500_1700``, ``og/mkid_800_1700``, ``paper/fig3_strehl_vs_magnitude``). Its
description is the first line of the file, a ``#`` comment (``tests/test_shipped.py``
holds every shipped file to that).
"""

from __future__ import annotations

import contextlib
import difflib
import importlib.resources
from dataclasses import dataclass
from pathlib import Path

import yaml

from soapy_pwfs.errors import ConfigError, OutputError
from soapy_pwfs.interfaces.preflight import check_output_dir
from soapy_pwfs.runtime.cache import atomic_write_bytes

#: The package that ``conf/`` installs as.
CONF_PACKAGE = "soapy_pwfs._conf"

#: The command that takes the files of each ``conf/`` subfolder (others: ``run``).
COMMAND_OF_FOLDER = {
    "paper": "paper",
    "soapy": "soapy",
    "dispersion": "dispersion",
    "broadband": "energy-resolution",
    "trade": "trade",
}

#: Native configurations and the Soapy YAML that models the same sensor inside Soapy:
#: ``soapy_pwfs examples NAME --out DIR`` copies the Soapy YAML with the native one.
#: ``tests/test_shipped.py`` checks that each pair agrees on the sensor.
SOAPY_TWINS: dict[str, tuple[str, ...]] = {"mkid_500_1700": ("soapy/mkid_pwfs",)}


@dataclass(frozen=True)
class ShippedConfig:
    """One shipped YAML file.

    Attributes
    ----------
    name : str
        Its path under ``conf/`` without ``.yaml``, as commands accept it.
    path : pathlib.Path
        The installed file.
    description : str
        One line: the file's first comment line.
    command : str
        The ``soapy_pwfs`` command that takes it (``run``, ``paper``, ``soapy``,
        ``dispersion`` or ``energy-resolution``; a ``run`` configuration also suits
        ``info``, ``sweep``,
        ``flux`` and ``bench``).
    """

    name: str
    path: Path
    description: str
    command: str

    @property
    def relative_path(self) -> Path:
        """The file's path under ``conf/`` (its place in a copy)."""
        return Path(f"{self.name}.yaml")


def shipped_root() -> Path:
    """The installed ``conf/`` folder.

    Raises
    ------
    ConfigError
        When the package data is missing (an editable install made before ``conf/``
        was mapped: reinstalling fixes it) or lies inside a zip archive.
    """
    try:
        root = importlib.resources.files(CONF_PACKAGE)
    except ModuleNotFoundError:
        raise ConfigError(
            "",
            f"the shipped configurations ({CONF_PACKAGE}) are not installed; "
            "reinstall the package (pip install -e . in a checkout)",
        ) from None
    if not isinstance(root, Path):  # a zipped install: copies would need extraction
        raise ConfigError("", f"the shipped configurations are inside an archive ({root})")
    return root


def description_of(path: Path) -> str:
    """The first line of a YAML file when it is a comment, without ``#`` and its end
    stop; empty otherwise."""
    with open(path, encoding="utf-8") as handle:
        first = handle.readline().strip()
    if not first.startswith("#"):
        return ""
    return first.lstrip("#").strip().rstrip(".:").strip()


def shipped_configs() -> list[ShippedConfig]:
    """Every shipped YAML file, sorted: the top-level folder first, then by subfolder."""
    root = shipped_root()
    found = []
    for path in root.rglob("*.yaml"):
        relative = path.relative_to(root)
        folder = relative.parts[0] if len(relative.parts) > 1 else ""
        found.append(
            ShippedConfig(
                name=relative.with_suffix("").as_posix(),
                path=path,
                description=description_of(path),
                command=COMMAND_OF_FOLDER.get(folder, "run"),
            )
        )
    return sorted(found, key=lambda c: ("/" in c.name, c.name))


def find_shipped(name: str) -> ShippedConfig | None:
    """The shipped configuration of that exact name, or None."""
    return next((c for c in shipped_configs() if c.name == name), None)


def get_shipped(name: str, option: str = "NAME") -> ShippedConfig:
    """The shipped configuration of that name; a ConfigError suggests the closest."""
    found = find_shipped(name)
    if found is None:
        raise ConfigError(option, f"no shipped configuration is named {name!r}{_hint(name)}")
    return found


def _hint(name: str) -> str:
    names = [c.name for c in shipped_configs()]
    close = difflib.get_close_matches(name, names, n=1)
    suggestion = f" (did you mean {close[0]}?)" if close else ""
    return f"{suggestion}; 'soapy_pwfs examples' lists them"


def _shipped_of_clone_path(path: Path) -> ShippedConfig | None:
    """The shipped configuration a clone path names (``conf/pwfs_1700.yaml``,
    ``conf/trade/detectors_8m.yaml``), or None."""
    parts = path.with_suffix("").parts if path.suffix.lower() in (".yaml", ".yml") else ()
    if "conf" not in parts:
        return None
    tail = parts[len(parts) - 1 - parts[::-1].index("conf") + 1 :]
    return find_shipped("/".join(tail)) if tail else None


def resolve_config_argument(text: str) -> str:
    """The file a command's configuration argument names: a path, or a shipped name.

    Parameters
    ----------
    text : str
        What the user typed: a path to a YAML file, or a shipped name such as
        ``mkid_500_1700``.

    Returns
    -------
    str
        ``text`` itself when it is not a shipped name, else the shipped file's path.

    Raises
    ------
    ConfigError
        When ``text`` is a shipped name and also names a local file (``NAME`` or
        ``NAME.yaml`` in the current folder: the user may mean an edited copy, so
        neither is guessed), or when it names neither a file nor a shipped
        configuration and has no YAML suffix (a mistyped name).
    """
    shipped = find_shipped(text)
    local = Path(text)
    if shipped is None:
        clone_path = _shipped_of_clone_path(local)
        if clone_path is not None and not local.exists():
            raise ConfigError(
                "",
                f"{text} does not exist here (a path inside the repository's clone); the "
                f"shipped configuration at that path runs by its name: {clone_path.name}",
            )
        if not local.exists() and local.suffix.lower() not in (".yaml", ".yml"):
            raise ConfigError(
                "", f"{text!r} is neither a file nor a shipped configuration{_hint(text)}"
            )
        return text  # a path: the loader reports a missing or bad file
    clashes = [p for p in (local, local.with_name(f"{local.name}.yaml")) if p.exists()]
    if clashes:
        raise ConfigError(
            "",
            f"{text!r} names both the local file {clashes[0]} and the shipped configuration "
            f"{shipped.name} ({shipped.path}); give the file as ./{clashes[0]}, or run from "
            "another folder for the shipped one",
        )
    return str(shipped.path)


def _paper_base(config: ShippedConfig) -> Path | None:
    """The base configuration a paper definition names (``config:``), resolved."""
    spec = yaml.safe_load(config.path.read_text(encoding="utf-8")) or {}
    base = spec.get("config")
    return (config.path.parent / base).resolve() if isinstance(base, str) else None


def companions(name: str) -> list[ShippedConfig]:
    """The shipped files that ``examples NAME --out`` copies with NAME.

    A paper definition comes with its base configuration (its ``config:``); a
    configuration comes with the paper definitions built on it and with its Soapy twin
    (:data:`SOAPY_TWINS`). Copied with the layout of ``conf/``, the definitions'
    relative ``config: ../NAME.yaml`` still finds the copied base.
    """
    target = get_shipped(name)
    everything = shipped_configs()
    by_path = {c.path.resolve(): c for c in everything}
    if target.command == "paper":
        base = by_path.get(_paper_base(target))
        return [base] if base is not None else []
    if target.command != "run":
        return []
    papers = [
        c for c in everything if c.command == "paper" and _paper_base(c) == target.path.resolve()
    ]
    return papers + [get_shipped(twin) for twin in SOAPY_TWINS.get(name, ())]


def copy_shipped(name: str, out_dir: Path, with_companions: bool = True) -> list[Path]:
    """Copy a shipped configuration (and its companions) into ``out_dir``.

    Parameters
    ----------
    name : str
        A shipped name.
    out_dir : pathlib.Path
        Destination folder (created if missing); files keep their place under
        ``conf/`` (``paper/fig1_module.yaml`` lands in ``out_dir/paper/``).
    with_companions : bool
        Also copy :func:`companions`.

    Returns
    -------
    list of pathlib.Path
        The files written, the named one first.

    Raises
    ------
    ConfigError
        An unknown name, an ``out_dir`` that is a file, or a destination file that
        already exists (nothing is overwritten, and nothing is copied then).
    OutputError
        A copy failed (full disk, ...).
    """
    target = get_shipped(name)
    chosen = [target, *(companions(name) if with_companions else [])]
    return _copy(chosen, Path(out_dir))


def copy_all_shipped(out_dir: Path) -> list[Path]:
    """Copy every shipped configuration into ``out_dir`` (the layout of ``conf/``);
    refuses, copying nothing, when any destination file exists."""
    return _copy(shipped_configs(), Path(out_dir))


def _copy(configs: list[ShippedConfig], out_dir: Path) -> list[Path]:
    targets = [(c.path, out_dir / c.relative_path) for c in configs]
    # Every refusal comes before the first copy, so a refused copy leaves nothing.
    existing = [dest for _, dest in targets if dest.exists() or dest.is_symlink()]
    if existing:
        more = f" (and {len(existing) - 1} more)" if len(existing) > 1 else ""
        raise ConfigError(
            "--out",
            f"{existing[0]} exists{more}; examples never overwrites: remove it or choose "
            "another --out",
        )
    for folder in sorted({dest.parent for _, dest in targets}):
        if folder.exists() and not folder.is_dir():
            raise ConfigError("--out", f"{folder} is an existing file, not a folder")
        for part in (folder, *folder.parents):
            if part.is_symlink() and not part.exists():
                raise ConfigError(
                    "--out", f"{part} is a link to nothing; remove it or choose another --out"
                )
    check_output_dir(out_dir)
    # Each file is written whole (temporary name, rename) and a failure takes back what
    # this copy wrote: a full disk leaves the folder as it was, never a 0-byte YAML.
    written: list[Path] = []
    made: list[Path] = []
    try:
        for source, dest in targets:
            for folder in reversed((dest.parent, *dest.parent.parents)):
                if not folder.exists():
                    folder.mkdir()
                    made.append(folder)
            atomic_write_bytes(dest, source.read_bytes())
            written.append(dest)
    except BaseException as exc:
        for path in written:
            with contextlib.suppress(OSError):
                path.unlink()
        for folder in reversed(made):
            with contextlib.suppress(OSError):
                folder.rmdir()
        if isinstance(exc, OSError):
            raise OutputError(
                f"cannot copy into {out_dir}: {exc.strerror or exc}; nothing was left there"
            ) from None
        raise
    return written
