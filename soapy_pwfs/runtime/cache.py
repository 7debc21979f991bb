"""All on-disk state in one place: cache directory, checked cache entries, FFTW wisdom,
atomic writes of files and folders, and the writability probe of output paths.

Every file the package writes goes through :func:`atomic_writer`: the bytes go to a
temporary name beside the target and are renamed over it only when complete, and the
temporary file is removed on *any* failure (full disk, permission, Ctrl-C), so a
failure never leaves a partial file or a stray temporary behind. A folder (a run
folder) is written the same way: filled under a hidden staging name
(:func:`staging_folder`) and renamed into place whole (:func:`publish_folder`).

Cache entries (:class:`DiskCache`) are NPZ files that carry, besides their arrays, a
``__meta__`` record: the entry's kind and key, the inputs the key was hashed from, and
a SHA-256 checksum of every array (name, dtype, shape, bytes). An entry that fails any
check (truncated, bit-flipped, all zeros, wrong shape, written for other inputs, or
without a record) is deleted and recomputed, with one warning line.

FFTW wisdom is made and used by :class:`soapy_pwfs.optics.fft.FFTBackend`, which only
hands bytes in and out (``optics`` reads no files and imports nothing above it);
:class:`WisdomFile` keeps those bytes in the cache directory, so that FFTW_MEASURE
planning is paid once per machine.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import logging
import math
import os
import re
import shutil
import tempfile
import threading
import time
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import IO, Any

import numpy as np
from numpy.lib import format as npy_format

__all__ = [
    "DiskCache",
    "LockHeldError",
    "WisdomFile",
    "array_checksum",
    "atomic_write_bytes",
    "atomic_write_text",
    "atomic_writer",
    "cache_entries",
    "clear_cache",
    "current_umask",
    "default_cache_dir",
    "exclusive_lock",
    "hash_inputs",
    "probe_writable",
    "publish_folder",
    "remove_dead_staging",
    "remove_stale_temporaries",
    "staging_folder",
]

log = logging.getLogger(__name__)

#: Suffix of every temporary file the package writes (so stale ones can be found).
TMP_SUFFIX = ".tmp"


def default_cache_dir() -> Path:
    """Directory for cached set-up products (``$SOAPY_PWFS_CACHE`` or ~/.cache/soapy_pwfs)."""
    env = os.environ.get("SOAPY_PWFS_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "soapy_pwfs"


_umask_lock = threading.Lock()


def current_umask() -> int:
    """This process's umask (read without changing it where the system allows)."""
    with contextlib.suppress(OSError, ValueError, IndexError):
        with open("/proc/self/status") as handle:  # Linux: no race with other threads
            for line in handle:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    with _umask_lock:  # elsewhere: set and restore at once
        mask = os.umask(0o022)
        os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_writer(path: Path, mode: str = "wb", **open_kwargs: Any) -> Iterator[IO[Any]]:
    """Open a temporary file beside ``path``; rename it onto ``path`` on success.

    On any exception (including KeyboardInterrupt) the temporary file is removed and
    the exception propagates; ``path`` is either its old self or the complete new file.
    ``open_kwargs`` go to :func:`open` (e.g. ``newline=""`` for the csv module).
    """
    path = Path(path)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=TMP_SUFFIX, dir=path.parent)
    tmp = Path(tmp_name)
    try:
        try:
            # mkstemp makes 0600; a file the package publishes honours the umask, as
            # open() would (a group's shared results folder must be able to read it)
            os.fchmod(fd, 0o666 & ~current_umask())
        except BaseException:
            os.close(fd)
            raise
        with os.fdopen(fd, mode, **open_kwargs) as handle:
            yield handle
            handle.flush()
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write bytes through a temporary file and an atomic rename."""
    with atomic_writer(path, "wb") as handle:
        handle.write(data)


def atomic_write_text(path: Path, text: str) -> None:
    """Write UTF-8 text through a temporary file and an atomic rename."""
    atomic_write_bytes(path, text.encode("utf-8"))


def probe_writable(folder: Path, suffix: str = TMP_SUFFIX) -> None:
    """Prove that entries can be created in ``folder`` (creates it and its parents).

    Makes and removes a hidden, uniquely named folder; raises the ``OSError`` of a
    read-only, full or missing location.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    os.rmdir(tempfile.mkdtemp(prefix=f".probe.{os.getpid()}.", suffix=suffix, dir=folder))


@contextlib.contextmanager
def staging_folder(target: Path, suffix: str = ".partial") -> Iterator[Path]:
    """A fresh hidden folder beside ``target`` (``.NAME.PID.XXXX.partial``), removed on exit.

    Fill it, then :func:`publish_folder` it onto ``target`` inside the block; whatever
    happens, no staging folder remains afterwards.
    """
    target = Path(target)
    staging = Path(
        tempfile.mkdtemp(prefix=f".{target.name}.{os.getpid()}.", suffix=suffix, dir=target.parent)
    )
    try:
        os.chmod(staging, 0o777 & ~current_umask())  # mkdtemp's 0700 -> what mkdir makes
        yield staging
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def publish_folder(staging: Path, target: Path) -> None:
    """Move a complete ``staging`` folder onto ``target``, replacing an old one whole.

    The old folder is first renamed aside (``.NAME.PID.XXXX.old``), so at every moment
    ``target`` is either the complete old folder, absent for an instant, or the
    complete new one, never a mix.
    """
    staging, target = Path(staging), Path(target)
    old = None
    if target.exists():
        old = Path(
            tempfile.mkdtemp(
                prefix=f".{target.name}.{os.getpid()}.", suffix=".old", dir=target.parent
            )
        )
        os.rmdir(old)
        os.rename(target, old)
    os.rename(staging, target)
    if old is not None:
        if old.is_symlink():  # rmtree refuses a link: it would stay, hidden, for ever
            old.unlink()
        else:
            shutil.rmtree(old, ignore_errors=True)


class LockHeldError(RuntimeError):
    """Another process holds the lock; ``owner`` is what it wrote (``pid N on HOST``)."""

    def __init__(self, path: Path, owner: str) -> None:
        super().__init__(f"{path} is locked by {owner}")
        self.path = path
        self.owner = owner


@contextlib.contextmanager
def exclusive_lock(path: Path) -> Iterator[None]:
    """Hold the lock file ``path`` (``flock``) for the block, or raise :class:`LockHeldError`.

    The kernel drops the lock when its process dies, even by SIGKILL, so no lock ever
    goes stale; the file holds the owner's pid and host for the refusal message, and
    is removed when the block ends.
    """
    import fcntl
    import socket

    path = Path(path)
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            owner = os.pread(fd, 200, 0).decode("utf-8", "replace").strip()
            os.close(fd)
            raise LockHeldError(path, owner or "a process that is starting") from None
        try:  # the previous owner may have removed the file between our open and flock
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    try:
        os.ftruncate(fd, 0)
        os.write(fd, f"pid {os.getpid()} on {socket.gethostname()}".encode())
        yield
    finally:
        with contextlib.suppress(OSError):
            os.unlink(path)
        os.close(fd)


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # pragma: no cover - another user's process
        return True
    return True


def remove_dead_staging(target: Path) -> None:
    """Delete the staging and old folders beside ``target`` left by killed writers.

    Only folders named by :func:`staging_folder` / :func:`publish_folder` for
    ``target`` whose writing process no longer runs.
    """
    target = Path(target)
    for path in target.parent.glob(f".{target.name}.*"):
        parts = path.name[len(target.name) + 2 :].split(".")
        if path.is_dir() and parts[-1] in ("partial", "old") and parts[0].isdigit():
            if not _pid_alive(int(parts[0])):
                shutil.rmtree(path, ignore_errors=True)


def remove_stale_temporaries(folder: Path, min_age_s: float = 60.0) -> int:
    """Delete temporary files left in ``folder`` by killed writers; returns how many.

    Only files older than ``min_age_s``: an atomic write lasts milliseconds, so a
    younger one may belong to another process writing into the same folder right now
    (two sweeps sharing a folder or a store).
    """
    removed = 0
    now = time.time()
    for tmp in Path(folder).glob(f".*{TMP_SUFFIX}"):
        with contextlib.suppress(OSError):
            if now - tmp.stat().st_mtime < min_age_s:
                continue
            tmp.unlink()
            removed += 1
    return removed


#: Names of the files a cache folder holds: checked entries (``<kind>_<key>.npz``),
#: FFTW wisdom, and the temporaries of writes in progress or killed.
_ENTRY_NAME = re.compile(r"[a-z][a-z0-9_]*_[0-9a-f]{16}\.npz")
_WISDOM_NAME = re.compile(r"fftw_wisdom_[a-z0-9_]+\.bin")
_TEMPORARY_NAME = re.compile(
    r"\.(?:[a-z][a-z0-9_]*_[0-9a-f]{16}\.npz|fftw_wisdom_[a-z0-9_]+\.bin)\..+\.tmp"
)


def _is_entry_file(path: Path) -> bool:
    """A checked entry by its name *and* its record: an NPZ holding ``__meta__``."""
    import zipfile

    if not _ENTRY_NAME.fullmatch(path.name):
        return False
    try:
        with zipfile.ZipFile(path) as archive:
            with archive.open("__meta__.npy") as member:
                meta = json.loads(str(npy_format.read_array(member, allow_pickle=False)))
    except Exception:  # not a zip, no record, a torn file: not recognisably ours
        return False
    return isinstance(meta, dict) and path.name == f"{meta.get('kind')}_{meta.get('key')}.npz"


def cache_entries(root: Path) -> tuple[list[Path], list[Path]]:
    """The files of ``root`` that this package wrote, and every other entry of it.

    Ours: checked entries (name and integrity record, see :class:`DiskCache`), FFTW
    wisdom files and the package's temporary files. Sub-folders are never ours.
    """
    ours: list[Path] = []
    foreign: list[Path] = []
    if not Path(root).is_dir():
        return ours, foreign
    for path in sorted(Path(root).iterdir()):
        plain = path.is_file() and not path.is_symlink()
        if plain and (
            _WISDOM_NAME.fullmatch(path.name)
            or _TEMPORARY_NAME.fullmatch(path.name)
            or _is_entry_file(path)
        ):
            ours.append(path)
        else:
            foreign.append(path)
    return ours, foreign


def clear_cache(root: Path) -> tuple[int, int, list[Path]]:
    """Delete the files this package wrote in the cache folder ``root``, and only those.

    Returns ``(files removed, bytes freed, entries kept)``: whatever the package did not
    write (recognised by name and record, :func:`cache_entries`) stays, sub-folders
    included.

    Raises
    ------
    ValueError
        When ``root`` holds entries but none written by this package: it is not a
        soapy_pwfs cache (``$SOAPY_PWFS_CACHE`` pointing at a home or data folder),
        and nothing is removed.
    """
    ours, foreign = cache_entries(root)
    if foreign and not ours:
        example = ", ".join(p.name for p in foreign[:3])
        raise ValueError(
            f"{root} does not look like a soapy_pwfs cache: none of its {len(foreign)} "
            f"entries ({example}{', ...' if len(foreign) > 3 else ''}) was written by "
            "soapy_pwfs; nothing was removed: check SOAPY_PWFS_CACHE"
        )
    removed = freed = 0
    for path in ours:
        with contextlib.suppress(OSError):
            size = path.stat().st_size
            path.unlink()
            removed += 1
            freed += size
    return removed, freed, foreign


def hash_inputs(payload: Any) -> str:
    """Short stable hash of a JSON-able payload (16 hex digits)."""
    text = json.dumps(payload, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def array_checksum(arrays: Mapping[str, np.ndarray]) -> str:
    """SHA-256 over the names, dtypes, shapes and bytes of arrays (sorted by name)."""
    digest = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        digest.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
        digest.update(a.tobytes())
    return digest.hexdigest()


class DiskCache:
    """NPZ cache of set-up products with integrity checks and atomic writes.

    Parameters
    ----------
    root : pathlib.Path, optional
        Cache directory; default :func:`default_cache_dir`.
    enabled : bool
        False makes every load a miss and every save a no-op.
    """

    def __init__(self, root: Path | None, enabled: bool = True) -> None:
        self.root = Path(root) if root is not None else default_cache_dir()
        self.enabled = enabled
        self.writable = enabled and _usable_cache_root(self.root)
        if self.writable and self.root.is_dir():
            # temporaries of writers killed mid-write (an entry is megabytes)
            remove_stale_temporaries(self.root)

    def path(self, kind: str, key: str) -> Path:
        """File that holds ``kind`` for ``key``."""
        return self.root / f"{kind}_{key}.npz"

    def remove(self, kind: str, key: str) -> None:
        """Remove an entry if it is there (the parts of a matrix stored whole)."""
        if self.writable:
            with contextlib.suppress(OSError):
                self.path(kind, key).unlink()

    def load(
        self,
        kind: str,
        key: str,
        shapes: Mapping[str, tuple[int, ...]] | None = None,
    ) -> dict[str, np.ndarray] | None:
        """Checked cached arrays, or None (missing, or discarded with one warning).

        Parameters
        ----------
        kind, key : str
            Entry identity.
        shapes : mapping, optional
            Array name -> expected shape; any other shape discards the entry.
        """
        if not self.enabled:
            return None
        path = self.path(kind, key)
        if not path.exists():
            return None
        try:
            arrays, meta = self._read(path)
            problem = self._check(arrays, meta, kind, key, shapes)
        except Exception as exc:
            problem = f"unreadable ({type(exc).__name__}: {exc})"
        if problem is None:
            return arrays
        log.warning("discarding damaged cache entry %s: %s; recomputing it", path.name, problem)
        with contextlib.suppress(OSError):
            path.unlink()
        return None

    @staticmethod
    def _read(path: Path) -> tuple[dict[str, np.ndarray], dict | None]:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files if k != "__meta__"}
            meta = json.loads(str(data["__meta__"])) if "__meta__" in data.files else None
        return arrays, meta

    @staticmethod
    def _check(
        arrays: dict[str, np.ndarray],
        meta: dict | None,
        kind: str,
        key: str,
        shapes: Mapping[str, tuple[int, ...]] | None,
    ) -> str | None:
        if meta is None:
            return "no integrity record"
        if meta.get("kind") != kind or meta.get("key") != key:
            return f"written for {meta.get('kind')}_{meta.get('key')}"
        if meta.get("inputs") is not None and hash_inputs(meta["inputs"]) != key:
            return "its stored inputs do not hash to its key"
        if meta.get("checksum") != array_checksum(arrays):
            return "checksum mismatch (the file was modified or corrupted)"
        for name, shape in (shapes or {}).items():
            if name not in arrays:
                return f"no array '{name}'"
            if tuple(arrays[name].shape) != tuple(shape):
                return f"'{name}' has shape {arrays[name].shape}, expected {tuple(shape)}"
        for name, a in arrays.items():
            if a.size and not np.any(a):
                return f"'{name}' is all zeros"
            if np.issubdtype(a.dtype, np.inexact) and not np.all(np.isfinite(a)):
                return f"'{name}' holds NaN or inf"
        return None

    def save(self, kind: str, key: str, inputs: Any = None, **arrays: np.ndarray) -> None:
        """Store arrays with their integrity record (atomic; a failure leaves nothing).

        Parameters
        ----------
        kind, key : str
            Entry identity.
        inputs : JSON-able, optional
            What ``key`` was hashed from (``key == hash_inputs(inputs)``); stored, and
            checked on load.
        **arrays : numpy.ndarray
        """
        if not self.writable:
            return
        path = self.path(kind, key)
        meta = {
            "kind": kind,
            "key": key,
            "inputs": inputs,
            "checksum": array_checksum(arrays),
        }
        buffer = io.BytesIO()
        np.savez(buffer, __meta__=np.array(json.dumps(meta, default=str)), **arrays)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            atomic_write_bytes(path, buffer.getvalue())
        except OSError as exc:  # a full or read-only cache must not stop a simulation
            log.warning("could not write cache file %s: %s", path, exc)


_unusable_roots_warned: set[str] = set()


def _usable_cache_root(root: Path) -> bool:
    """Whether entries can be written under ``root``; warns once per folder when not.

    A cache that cannot be written (a file in its place, a read-only or full folder)
    must not stop a simulation: its entries are still read where they can be, nothing
    is written, and the user is told once how to get a working cache back.
    """
    try:
        probe_writable(root)
        return True
    except OSError as exc:
        if str(root) not in _unusable_roots_warned:
            _unusable_roots_warned.add(str(root))
            log.warning(
                "cache folder %s cannot be written (%s): running without storing set-up "
                "products; point SOAPY_PWFS_CACHE at a writable folder to keep them",
                root,
                exc.strerror or type(exc).__name__,
            )
        return False


class WisdomFile:
    """FFTW wisdom kept in a file: the ``wisdom`` store of ``optics.fft.FFTBackend``.

    Reading never fails: a missing, unreadable or damaged file is no wisdom (FFTW then
    plans from scratch). Writing is atomic, and a failure (read-only home, full disk)
    is logged at debug level, never raised: wisdom only saves planning time.

    Parameters
    ----------
    path : pathlib.Path
        The wisdom file.
    """

    # Several backends (one per FFT worker thread) save after each plan.
    _lock = threading.Lock()

    def __init__(self, path: Path) -> None:
        self.path = Path(path)

    @classmethod
    def default(cls, precision: str) -> WisdomFile:
        """The wisdom file of ``precision`` in :func:`default_cache_dir`."""
        return cls(default_cache_dir() / f"fftw_wisdom_{precision}.bin")

    def read(self) -> bytes | None:
        """The stored wisdom, or None when there is none to read."""
        try:
            return self.path.read_bytes()
        except OSError:
            return None

    def write(self, data: bytes) -> None:
        """Replace the stored wisdom (atomically; failures are logged, not raised)."""
        try:
            with self._lock:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                atomic_write_bytes(self.path, data)
        except OSError as exc:
            log.debug("could not save FFTW wisdom to %s: %s", self.path, exc)

    def __repr__(self) -> str:
        return f"WisdomFile({str(self.path)!r})"


def json_safe(value: Any) -> Any:
    """The value with numpy types as Python ones and non-finite floats as strings ("inf")."""
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, (np.floating, float)):
        v = float(value)
        return v if math.isfinite(v) else str(v)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.ndarray):
        return json_safe(value.tolist())
    return value
