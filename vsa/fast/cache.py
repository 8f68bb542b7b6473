"""The package's one disk cache: entries checked before use, bounded in size, private to the user.

Book chapter: ``book/10_sampling_time.ipynb`` (the compiled stages); ``book/12_robustness.ipynb`` (sweeps).

An entry is a file (a compiled library, a sweep row as JSON) with a sidecar ``.sha256`` (JSON) holding its
size and SHA-256; :meth:`Cache.get` returns it only when both match, and removes a damaged
entry (truncated, emptied, replaced). The root, ``$VSA_CACHE_DIR`` or ``~/.cache/vsa``, and each
cache's folder are created private (mode 0700) and refused when another user can write to them,
since a compiled library is code that runs in the process that loads it. Each cache keeps at
most ``max_bytes``, evicting the least recently used entries; build folders and temporary files
left by a killed process are removed. ``VSA_NO_CACHE=1`` switches the cache off (its users read
it with :func:`env_flag`).
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import stat
import tempfile
import time
from pathlib import Path

_TRUE, _FALSE = {"1", "true", "yes", "on"}, {"", "0", "false", "no", "off"}

#: Age (s) after which a build folder or temporary file is removed even if its process still runs.
STALE_SECONDS = 3600.0


def env_flag(name: str) -> bool:
    """The environment variable ``name`` as a bool (unset: False); a value neither true nor false is refused."""
    value = os.environ.get(name, "").strip().lower()
    if value not in _TRUE | _FALSE:
        raise ValueError(f"environment variable {name}={os.environ[name]!r}: use 1/true/yes/on or 0/false/no/off")
    return value in _TRUE


def cache_root() -> Path:
    """``$VSA_CACHE_DIR`` (``~`` expanded), else ``~/.cache/vsa``."""
    env = os.environ.get("VSA_CACHE_DIR", "").strip()
    return Path(env).expanduser() if env else Path.home() / ".cache" / "vsa"


class CacheError(OSError):
    """The cache cannot be used here (the message says why)."""


def _private_folder(path: Path) -> None:
    """Create ``path`` (mode 0700) if missing; refuse it unless it is a folder of this user that only they can write."""
    try:
        path.mkdir(parents=True, exist_ok=True, mode=0o700)
    except FileExistsError:
        raise CacheError(f"cache folder {path} is a file, not a folder") from None
    except OSError as exc:
        raise CacheError(f"cache folder {path}: {exc.strerror or exc}") from None
    st = path.stat()
    if not stat.S_ISDIR(st.st_mode):
        raise CacheError(f"cache folder {path} is a file, not a folder")
    if st.st_uid != os.getuid() or st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        raise CacheError(f"cache folder {path} can be written by other users; not used (chmod 700 it)")
    if not os.access(path, os.W_OK | os.X_OK):
        raise CacheError(f"cache folder {path} is not writable")


class Cache:
    """Entries of one kind (``name``: ``"compiled"``, ``"sweep"``) under :func:`cache_root`.

    Examples
    --------
    >>> import tempfile; os.environ["VSA_CACHE_DIR"] = tempfile.mkdtemp()
    >>> c = Cache("demo")
    >>> path = c.put("k1", b"data", ".txt")
    >>> c.get("k1", ".txt").read_bytes()
    b'data'
    >>> _ = path.write_bytes(b"dat"); c.get("k1", ".txt") is None      # damaged: removed
    True
    """

    def __init__(self, name: str, max_bytes: int = 256 * 2**20) -> None:
        root = cache_root()
        self.dir = root / name
        self.max_bytes = max_bytes
        _private_folder(root)
        _private_folder(self.dir)
        self._clean()

    def _clean(self) -> None:
        """Remove the build folders and temporary files of processes that are gone, or stale."""
        for p in [*self.dir.glob(".build-*"), *self.dir.glob(".tmp-*")]:
            pid = p.name.split("-")[1]
            try:
                stale = not (pid.isdigit() and Path(f"/proc/{pid}").exists()) \
                    or time.time() - p.stat().st_mtime > STALE_SECONDS
            except FileNotFoundError:          # removed meanwhile by another process
                continue
            if stale and p.is_dir():
                shutil.rmtree(p, ignore_errors=True)
            elif stale:
                p.unlink(missing_ok=True)

    def build_dir(self) -> Path:
        """A fresh private folder for building an entry (removed by the caller, or by the next process)."""
        return Path(tempfile.mkdtemp(prefix=f".build-{os.getpid()}-", dir=self.dir))

    def _paths(self, key: str, suffix: str) -> tuple[Path, Path]:
        entry = self.dir / f"{key}{suffix}"
        return entry, entry.with_name(entry.name + ".sha256")

    def get(self, key: str, suffix: str = "") -> Path | None:
        """The entry's file if present and intact (size and SHA-256 as recorded), else None."""
        entry, meta = self._paths(key, suffix)
        try:
            want = json.loads(meta.read_text())
            data = entry.read_bytes()
            if len(data) == want["size"] and hashlib.sha256(data).hexdigest() == want["sha256"]:
                _touch(entry)                          # recently used
                return entry
        except (OSError, ValueError, KeyError, TypeError):
            if not entry.exists() and not meta.exists():
                return None
        entry.unlink(missing_ok=True)                  # damaged: removed, to be rebuilt
        meta.unlink(missing_ok=True)
        return None

    def put(self, key: str, data: bytes, suffix: str = "") -> Path:
        """Store ``data`` as the entry ``key`` (written atomically), then evict beyond ``max_bytes``."""
        entry, meta = self._paths(key, suffix)
        record = json.dumps({"size": len(data), "sha256": hashlib.sha256(data).hexdigest()}).encode()
        for path, content in ((entry, data), (meta, record)):
            fd, tmp = tempfile.mkstemp(prefix=f".tmp-{os.getpid()}-", dir=self.dir)
            try:
                with os.fdopen(fd, "wb") as fh:
                    fh.write(content)
                os.replace(tmp, path)
            finally:
                Path(tmp).unlink(missing_ok=True)
        _touch(entry)
        self._evict(keep=entry)
        return entry

    def _evict(self, keep: Path) -> None:
        entries = []
        for p in self.dir.iterdir():
            if not p.name.startswith(".") and not p.name.endswith(".sha256"):
                try:
                    st = p.stat()
                except FileNotFoundError:
                    continue
                entries.append((st.st_mtime_ns, st.st_size, p))
        total = 0
        for _, size, p in sorted(entries, key=lambda e: e[0], reverse=True):
            total += size
            if total > self.max_bytes and p != keep:
                p.unlink(missing_ok=True)
                p.with_name(p.name + ".sha256").unlink(missing_ok=True)


def _touch(path: Path) -> None:
    """Stamp ``path`` with the time now, to the nanosecond (file systems' own clocks tick in milliseconds)."""
    now = time.time_ns()
    os.utime(path, ns=(now, now))
