"""vsa.fast.cache: verified entries, private folders, bounded size, leftovers of killed processes."""
import contextlib
import os
import subprocess
import time
from pathlib import Path

import pytest

from vsa.fast.cache import STALE_SECONDS, Cache, CacheError, cache_root, env_flag


@pytest.fixture(autouse=True)
def cache_dir(tmp_path, monkeypatch):
    root = tmp_path / "cache"
    monkeypatch.setenv("VSA_CACHE_DIR", str(root))
    return root


@contextlib.contextmanager
def tmpfs(path: Path, options: str):
    """A tmpfs mounted at ``path`` with ``options`` (root only; skips otherwise)."""
    path.mkdir()
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    proc = subprocess.run(["mount", "-t", "tmpfs", "-o", f"{options},size=4m", "tmpfs", str(path)],
                          capture_output=True, text=True)
    if proc.returncode:
        pytest.skip(f"cannot mount a tmpfs here: {proc.stderr.strip()}")
    try:
        yield path
    finally:
        subprocess.run(["umount", str(path)], check=True)


def dead_pid() -> int:
    """A process id no process can have (above the kernel's pid_max)."""
    return int(Path("/proc/sys/kernel/pid_max").read_text()) + 1


def test_entries_are_verified_and_a_damaged_one_is_removed(cache_dir):
    c = Cache("t")
    path = c.put("k", b"0123456789", ".bin")
    assert path.parent == cache_dir / "t" and c.get("k", ".bin").read_bytes() == b"0123456789"
    path.write_bytes(b"01234")                             # truncated
    assert c.get("k", ".bin") is None and not path.exists() and not Path(f"{path}.sha256").exists()
    c.put("k", b"0123456789", ".bin").write_bytes(b"x123456789")   # same size, other bytes
    assert c.get("k", ".bin") is None and not path.exists()
    c.put("k", b"abc", ".bin")
    Path(f"{path}.sha256").unlink()                          # no record: not trusted
    assert c.get("k", ".bin") is None and not path.exists()
    assert c.get("never-stored", ".bin") is None
    assert not list((cache_dir / "t").glob(".tmp-*"))      # written atomically, nothing left


def test_cache_is_bounded_and_evicts_least_recently_used(cache_dir):
    c = Cache("t", max_bytes=250)
    c.put("a", b"a" * 100)
    c.put("b", b"b" * 100)
    assert c.get("a") is not None                         # a used after b
    c.put("c", b"c" * 100)                                # 300 bytes > 250: b goes
    assert c.get("b") is None and not (cache_dir / "t" / "b.sha256").exists()
    assert c.get("a") is not None and c.get("c") is not None
    c.put("big", b"x" * 1000)                             # larger than the bound: kept alone
    assert c.get("big") is not None and c.get("a") is None and c.get("c") is None


def test_tilde_in_VSA_CACHE_DIR_is_expanded(tmp_path, monkeypatch):
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.setenv("VSA_CACHE_DIR", "~/my cache")
    assert cache_root() == tmp_path / "my cache"
    assert Cache("t").dir == tmp_path / "my cache" / "t" and (tmp_path / "my cache" / "t").is_dir()
    monkeypatch.setenv("VSA_CACHE_DIR", "  ")
    assert cache_root() == tmp_path / ".cache" / "vsa"


def test_folders_are_created_private(cache_dir):
    Cache("t")
    for d in (cache_dir, cache_dir / "t"):
        assert d.stat().st_mode & 0o777 == 0o700


def test_cache_folder_that_is_a_file_is_refused_with_reason(cache_dir):
    cache_dir.write_text("not a folder")
    with pytest.raises(CacheError, match=f"cache folder {cache_dir} is a file"):
        Cache("t")
    cache_dir.unlink()
    cache_dir.mkdir(mode=0o700)
    (cache_dir / "t").write_text("")
    with pytest.raises(CacheError, match="t is a file"):
        Cache("t")


@pytest.mark.parametrize("which", ["root", "named"])
def test_group_writable_cache_folder_is_refused(cache_dir, which):
    Cache("t")
    (cache_dir if which == "root" else cache_dir / "t").chmod(0o770)
    with pytest.raises(CacheError, match="can be written by other users"):
        Cache("t")


def test_read_only_cache_folder_is_refused(tmp_path, monkeypatch):
    with tmpfs(tmp_path / "ro", "ro") as mnt:
        monkeypatch.setenv("VSA_CACHE_DIR", str(mnt / "vsa"))
        with pytest.raises(CacheError, match="Read-only file system"):
            Cache("t")


def test_killed_build_leftovers_are_removed(cache_dir):
    c = Cache("t")
    dead, alive = dead_pid(), os.getpid()
    (cache_dir / "t" / f".build-{dead}-x").mkdir()
    (cache_dir / "t" / f".build-{dead}-x" / "half.so").write_bytes(b"\x7fELF")
    (cache_dir / "t" / f".tmp-{dead}-y").write_bytes(b"half an entry")
    mine = c.build_dir()
    old = cache_dir / "t" / f".build-{alive}-old"
    old.mkdir()
    stamp = time.time() - STALE_SECONDS - 60               # its process lives, but an hour is too long
    os.utime(old, (stamp, stamp))
    Cache("t")
    left = sorted(p.name for p in (cache_dir / "t").iterdir())
    assert left == [mine.name]


@pytest.mark.parametrize("value, expected", [("", False), ("0", False), ("no", False), ("OFF", False),
                                             ("1", True), (" true ", True), ("Yes", True), ("on", True)])
def test_VSA_NO_CACHE_parse_is_strict(monkeypatch, value, expected):
    monkeypatch.setenv("VSA_NO_CACHE", value)
    assert env_flag("VSA_NO_CACHE") is expected
    monkeypatch.delenv("VSA_NO_CACHE")
    assert env_flag("VSA_NO_CACHE") is False


@pytest.mark.parametrize("value", ["2", "y", "enable", "nope", "1 0"])
def test_VSA_NO_CACHE_other_values_are_refused(monkeypatch, value):
    monkeypatch.setenv("VSA_NO_CACHE", value)
    with pytest.raises(ValueError, match=f"VSA_NO_CACHE={value!r}"):
        env_flag("VSA_NO_CACHE")
