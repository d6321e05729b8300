"""An on-disk cache of derived geometry, keyed by the content it is derived from.

Interactive commands re-derive the same geometry from the same inputs on every run: the
convex pieces of a model's clipped solids (a half-space intersection and convex hulls per
solid, plus importing ``scipy.spatial`` for them) and the triangulation of a raw scan.
This module keeps such results as ``.npz`` files (plain arrays, never pickles) in one
directory:

- ``$WORLDMODEL_CACHE`` if set (``off``, ``0`` or an empty value disable the cache),
  else ``$XDG_CACHE_HOME/worldmodel``, else ``~/.cache/worldmodel``.

An entry is named by a digest of *everything* its value depends on: the input's content
(array bytes, not a file name or a time stamp), the parameters, the source of the code
that computes it (:func:`source_digest`) and the versions of the libraries it calls. A
changed input, parameter or code gives another name, so a stale entry is never read; the
digest is also stored inside the entry and compared on reading (a renamed or truncated
file is a miss). Entries are written atomically (:mod:`worldmodel.atomic`), so concurrent
processes never see half a file; a cache that cannot be written (read-only, full) is
skipped without a word, since it only saves time. The least recently used entries are
removed when the directory outgrows :data:`MAX_BYTES` (``$WORLDMODEL_CACHE_MB``).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import importlib.util
import os
import struct
import zipfile
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["CACHE_ENV", "MAX_BYTES", "Digest", "cache_dir", "library_digest", "load", "source_digest", "store"]

#: Environment variable naming the cache directory (``off``/``0``/empty: no cache).
CACHE_ENV = "WORLDMODEL_CACHE"
#: Environment variable bounding the cache's size, megabytes.
SIZE_ENV = "WORLDMODEL_CACHE_MB"
#: Default bound on the cache directory's size (least recently used entries go first).
MAX_BYTES = 1 << 30
# Bumped when the layout of entries changes.
_LAYOUT = b"worldmodel-cache-1"
_KEY = "__key__"
_OFF = {"", "0", "off", "no", "false", "none"}


def cache_dir() -> Path | None:
    """The cache directory (module doc), or None when the cache is switched off.

    Examples
    --------
    >>> import os
    >>> saved = os.environ.get("WORLDMODEL_CACHE")
    >>> os.environ["WORLDMODEL_CACHE"] = "off"
    >>> cache_dir() is None
    True
    >>> _ = os.environ.pop("WORLDMODEL_CACHE") if saved is None else os.environ.update(WORLDMODEL_CACHE=saved)
    """
    value = os.environ.get(CACHE_ENV)
    if value is not None:
        return None if value.strip().lower() in _OFF else Path(value).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "worldmodel"


class Digest:
    """A content digest (BLAKE2b) fed with typed values, so that different values of
    different types never feed the same bytes.

    Examples
    --------
    >>> a = Digest().update(np.arange(3.0), 1.5, "x").hexdigest()
    >>> b = Digest().update(np.arange(3.0), 1.5, "x").hexdigest()
    >>> c = Digest().update(np.arange(3), 1.5, "x").hexdigest()  # int64, not float64
    >>> a == b, a == c
    (True, False)
    """

    def __init__(self) -> None:
        self._h = hashlib.blake2b(_LAYOUT, digest_size=20)

    def _tag(self, tag: bytes, payload: bytes = b"") -> None:
        self._h.update(tag + struct.pack("<Q", len(payload)) + payload)

    def update(self, *values: Any) -> Digest:
        """Feed values: None, bool, int, float, str, bytes, numpy arrays and scalars,
        sequences, mappings and dataclass instances (their type name and every field).

        Raises
        ------
        TypeError
            Any other type (the caller then computes without the cache).
        """
        for v in values:
            self._value(v)
        return self

    def _value(self, v: Any) -> None:
        t = type(v)  # the common exact types first: a model digests thousands of values
        if t is float:
            self._h.update(b"F" + struct.pack("<d", v))
        elif t is np.ndarray and v.flags.c_contiguous and not v.dtype.hasobject:
            self._tag(b"A", f"{v.dtype.str}{v.shape}".encode())
            self._h.update(v.data.cast("B") if v.size and v.ndim else v.tobytes())
        elif t is int:
            self._tag(b"I", str(v).encode())
        elif t is str:
            self._tag(b"U", v.encode())
        elif v is None:
            self._tag(b"N")
        elif isinstance(v, bool | np.bool_):
            self._tag(b"B", b"1" if v else b"0")
        elif isinstance(v, np.ndarray):
            if v.dtype.hasobject:
                raise TypeError("object arrays have no content digest")
            a = np.ascontiguousarray(v)
            self._tag(b"A", f"{a.dtype.str}{a.shape}".encode())
            self._h.update(a.tobytes())
        elif isinstance(v, np.generic):
            self._tag(b"S", v.dtype.str.encode() + v.tobytes())
        elif isinstance(v, int):
            self._tag(b"I", str(v).encode())
        elif isinstance(v, float):
            self._h.update(b"F" + struct.pack("<d", v))
        elif isinstance(v, str):
            self._tag(b"U", v.encode())
        elif isinstance(v, bytes):
            self._tag(b"Y", v)
        elif hasattr(t, "__dataclass_fields__"):
            self._tag(b"D", f"{t.__module__}.{t.__qualname__}".encode())
            for name in _field_names(t):
                self._tag(b"K", name.encode())
                self._value(getattr(v, name))
        elif isinstance(v, Mapping):
            self._tag(b"M", str(len(v)).encode())
            for k in sorted(v, key=repr):
                self._value(k)
                self._value(v[k])
        elif isinstance(v, list | tuple):
            self._tag(b"L", str(len(v)).encode())
            for x in v:
                self._value(x)
        else:
            raise TypeError(f"no content digest for {type(v).__name__}")

    def hexdigest(self) -> str:
        return self._h.hexdigest()


@functools.cache
def _field_names(cls: type) -> tuple[str, ...]:
    return tuple(f.name for f in dataclasses.fields(cls))


@functools.cache
def source_digest(*modules: str) -> bytes:
    """Digest of the source files of ``modules`` (dotted names, found without importing
    them): any edit to that code makes a new cache key."""
    h = hashlib.blake2b(digest_size=20)
    for name in modules:
        spec = importlib.util.find_spec(name)
        origin = getattr(spec, "origin", None)
        h.update(name.encode() + b"\0")
        if origin and os.path.isfile(origin):
            h.update(Path(origin).read_bytes())
    return h.digest()


@functools.cache
def library_digest(*packages: str) -> bytes:
    """Digest of installed libraries' versions (their ``version.py`` or ``__init__.py``
    source, read without importing them): a library upgrade makes a new cache key."""
    h = hashlib.blake2b(digest_size=20)
    for name in packages:
        spec = importlib.util.find_spec(name)
        h.update(name.encode() + b"\0")
        if spec is None or not spec.submodule_search_locations:
            continue
        root = Path(next(iter(spec.submodule_search_locations)))
        for candidate in ("version.py", "_version.py", "__init__.py"):
            if (root / candidate).is_file():
                h.update((root / candidate).read_bytes())
                break
    return h.digest()


def _entry(kind: str, key: str) -> Path | None:
    root = cache_dir()
    return None if root is None else root / kind / f"{key}.npz"


def load(kind: str, key: str) -> dict[str, np.ndarray] | None:
    """The arrays stored under ``kind``/``key``, or None (no cache, no entry, an entry
    that does not hold ``key`` or cannot be read).

    Examples
    --------
    >>> import os, tempfile
    >>> os.environ["WORLDMODEL_CACHE"] = tempfile.mkdtemp()
    >>> key = Digest().update("example").hexdigest()
    >>> load("demo", key) is None
    True
    >>> store("demo", key, {"x": np.arange(3)})
    True
    >>> load("demo", key)["x"].tolist()
    [0, 1, 2]
    >>> del os.environ["WORLDMODEL_CACHE"]
    """
    path = _entry(kind, key)
    if path is None or not path.is_file():
        return None
    try:
        with open(path, "rb") as fh, np.load(fh, allow_pickle=False) as z:
            if _KEY not in z.files or bytes(z[_KEY]).decode() != key:
                return None
            out = {name: z[name] for name in z.files if name != _KEY}
        os.utime(path)  # recently used: pruned last
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
        return None
    return out


def store(kind: str, key: str, arrays: Mapping[str, np.ndarray]) -> bool:
    """Store ``arrays`` under ``kind``/``key`` atomically; False when the cache is off or
    cannot be written (never an error: the cache only saves time)."""
    from .atomic import atomic_path

    path = _entry(kind, key)
    if path is None:
        return False
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            np.savez(fh, **{_KEY: np.frombuffer(key.encode(), dtype=np.uint8)}, **dict(arrays))
        _prune(path.parent.parent, keep=path)
    except OSError:
        return False
    return True


def _max_bytes() -> int:
    try:
        return int(float(os.environ[SIZE_ENV]) * 1e6)
    except (KeyError, ValueError):
        return MAX_BYTES


def _prune(root: Path, keep: Path) -> None:
    """Remove least recently used entries until the cache fits :func:`_max_bytes`."""
    entries: list[tuple[float, int, Path]] = []
    for kind in _iterdirs(root):
        for p in kind.glob("*.npz"):
            try:
                st = p.stat()
            except OSError:
                continue
            entries.append((st.st_mtime, st.st_size, p))
    total, limit = sum(e[1] for e in entries), _max_bytes()
    for _, size, p in sorted(entries):
        if total <= limit:
            break
        if p == keep:
            continue
        try:
            p.unlink()
            total -= size
        except OSError:
            pass


def _iterdirs(root: Path) -> Iterable[Path]:
    try:
        return [p for p in root.iterdir() if p.is_dir()]
    except OSError:
        return []
