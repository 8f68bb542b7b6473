"""Output paths checked before any work, and a run's files renamed into their folders as one set.

Book chapter: ``book/08_reproduction.ipynb`` (the results of ``make figures``).

A set (:class:`StagedSet`) is written into a hidden staging folder *inside* each target folder
(``.vsa-staging-<pid>-*``: every rename stays on one file system, a mount point too). At the
commit, with SIGINT/SIGTERM/SIGHUP held back (:func:`signals_deferred`), the old
``manifest.json`` is removed, each staged file renamed over its target, stale members of the old
set removed, and the new ``manifest.json`` (each file's SHA-256 and size, and the provenance)
renamed in last. Nothing else in the folders is touched: foreign files, the folder itself, its
mode and owner. A reader trusts the files its manifest matches; only a SIGKILL amid the renames
leaves files without a manifest. The next run removes the staging folders of dead processes.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import signal
import tempfile
from pathlib import Path
from threading import current_thread, main_thread


class OptionError(ValueError):
    """A bad option or output path of the experiment or a sweep; ``option`` names it (``"out"``)."""

    def __init__(self, option: str, message: str) -> None:
        super().__init__(message)
        self.option = option


def resolved(path: str | os.PathLike, option: str) -> Path:
    """``path`` absolute with symlinks and ``..`` resolved; an empty path or a symlink loop is refused."""
    if not str(path).strip():
        raise OptionError(option, f"{option} must be a path, got {str(path)!r}")
    try:
        p = Path(path).resolve()
    except (RuntimeError, OSError) as exc:          # a symlink loop (RuntimeError up to Python 3.12)
        raise OptionError(option, f"{option} {str(path)!r} cannot be resolved: {exc}") from None
    if (q := next(q for q in (p, *p.parents) if q.exists())) != p and not q.is_dir():   # the nearest one: a folder
        raise OptionError(option, f"{option} {str(path)!r}: {q} exists and is not a folder")
    return p


def output_dir(path: str | os.PathLike, option: str = "out") -> Path:
    """``path`` resolved as an output folder: new or a folder, not the current folder or a parent of it."""
    p, cwd = resolved(path, option), Path.cwd().resolve()
    if p.exists() and not p.is_dir():
        raise OptionError(option, f"{option} {str(path)!r} exists and is not a folder")
    if p == cwd or p in cwd.parents:
        raise OptionError(option, f"{option} {str(path)!r} is {p}, the current folder or one of its parents: "
                                  "give the results a folder of their own")
    return p


def output_file(path: str | os.PathLike, option: str, protect: tuple[Path, ...] = ()) -> Path:
    """``path`` resolved as an output file: not a folder, none of ``protect``, in a writable folder."""
    p = resolved(path, option)
    if p.is_dir() or str(path).endswith(os.sep):
        raise OptionError(option, f"{option} {str(path)!r} is a folder; give a file name")
    if any(p == q.resolve() for q in protect):
        raise OptionError(option, f"{option} {str(path)!r} is the sweep file itself; it would be overwritten")
    folder = next(q for q in p.parents if q.exists())
    try:
        fd, probe = tempfile.mkstemp(prefix=".vsa-probe-", dir=folder)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise OptionError(option, f"{option}: cannot write in {folder}: {exc.strerror or exc}") from None
    return p


@contextlib.contextmanager
def signals_deferred():
    """Hold SIGINT, SIGTERM and SIGHUP back until the block is done, then deliver the first (main thread)."""
    got: list[int] = []
    sigs = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP) if current_thread() is main_thread() else ()
    old = {s: signal.signal(s, lambda n, _: got.append(n)) for s in sigs}
    try:
        yield
    finally:
        for s, handler in old.items():
            signal.signal(s, signal.SIG_DFL if handler is None else handler)
        if got:
            signal.raise_signal(got[0])


class StagedSet:
    """The files of one run in the folders ``dirs`` (option -> folder), renamed in together by :meth:`commit`.

    Write each file into :meth:`folder` of its option; without a commit (an error, an interrupt)
    the staging folders are removed and the earlier set stays as it was.
    """

    def __init__(self, dirs: dict[str, Path], manifest: Path) -> None:
        self.dirs, self.manifest = dirs, manifest
        self._stages, self._created = {}, []       # target -> staging folder; the folders made here

    def __enter__(self) -> StagedSet:
        for option, target in self.dirs.items():
            try:
                if target not in self._stages:
                    self._created += [q for q in (*reversed(target.parents), target) if not q.exists()]
                    target.mkdir(parents=True, exist_ok=True)
                    for old in target.glob(".vsa-staging-*"):          # of a killed process
                        if not Path(f"/proc/{old.name.split('-')[2]}").exists():
                            shutil.rmtree(old, ignore_errors=True)
                    self._stages[target] = Path(tempfile.mkdtemp(prefix=f".vsa-staging-{os.getpid()}-",
                                                                 dir=target))
            except BaseException as exc:          # a signal amid the set-up too: nothing is left behind
                self.__exit__()
                if not isinstance(exc, OSError):
                    raise
                raise OptionError(option, f"{option}: cannot write in {target}: {exc.strerror}") from None
        return self

    def folder(self, option: str) -> Path:
        """The staging folder of ``option``'s target folder."""
        return self._stages[self.dirs[option]]

    def commit(self, provenance: dict, stale: tuple | list = ()) -> None:
        """Rename the staged files in, remove the ``stale`` files not among them, write the manifest last."""
        files, names = {}, set()
        for target, stage in self._stages.items():
            for f in sorted(stage.iterdir()):
                data, names = f.read_bytes(), names | {target / f.name}
                files[os.path.relpath(target / f.name, self.manifest.parent)] = {
                    "sha256": hashlib.sha256(data).hexdigest(), "bytes": len(data)}
        tmp = self._stages[self.manifest.parent] / ".manifest"
        tmp.write_text(json.dumps({"files": files, "provenance": provenance}, indent=2, sort_keys=True))
        with signals_deferred():
            self.manifest.unlink(missing_ok=True)
            for target, stage in self._stages.items():
                for f in stage.iterdir():
                    if f != tmp:
                        os.replace(f, target / f.name)
            for p in set(stale) - names:
                p.unlink(missing_ok=True)
            os.replace(tmp, self.manifest)
        self._created = []

    def __exit__(self, *exc) -> None:
        for stage in self._stages.values():
            shutil.rmtree(stage, ignore_errors=True)
        for q in reversed(self._created):          # the folders this run made, if still empty
            with contextlib.suppress(OSError):
                q.rmdir()
