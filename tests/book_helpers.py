"""Shared helpers of ``test_notebooks.py`` and ``test_book_build.py``: executing the chapters.

Each chapter ``book/*.ipynb`` is executed in the fast mode at most once for a given content of
the chapter and of the package: the executed copy is kept in ``book/_build/.executed/`` under a
key of both, so ``test_notebooks.py`` (which checks that every cell runs, on several workers)
and ``test_book_build.py`` (which builds the HTML book from the executed copies, in a later
process) execute no chapter twice.
"""
from __future__ import annotations

import hashlib
import os
import re
from pathlib import Path

import nbclient
import nbformat
from nbclient.exceptions import CellExecutionError, CellTimeoutError, DeadKernelError

ROOT = Path(__file__).resolve().parents[1]
BOOK = ROOT / "book"

#: Seconds per cell (the closed-loop chapters are long even in the fast mode).
CELL_TIMEOUT = 900
KERNEL = "python3"


def notebooks() -> list[Path]:
    """Every notebook of the book, in file-name (= chapter) order."""
    return sorted(BOOK.glob("*.ipynb"))


#: Matplotlib backend of the kernels: the inline backend, headless like Agg (it renders with
#: Agg) but it also puts each figure into the cell's outputs. With MPLBACKEND=Agg (which the
#: Makefile and conftest.py set for Python processes) a kernel's ``plt.show()`` only warns and
#: the book would have no figures.
KERNEL_MPLBACKEND = "module://matplotlib_inline.backend_inline"


def kernel_env() -> dict[str, str]:
    """Environment of the kernels: the test's own, plus the fast mode and a headless backend."""
    env = dict(os.environ)
    env.update(VSA_FAST="1", MPLBACKEND=KERNEL_MPLBACKEND)
    return env


_ANSI = re.compile(r"\x1b\[[0-9;]*[A-Za-z]")


class NotebookFailed(Exception):
    """A cell raised, timed out, or the kernel died; the message shows the cell and its error."""

    def __init__(self, message: str):
        super().__init__(_ANSI.sub("", message))  # IPython colours the traceback


_results: dict[Path, nbformat.NotebookNode | NotebookFailed] = {}
EXECUTED = BOOK / "_build" / ".executed"


def _key(path: Path) -> str:
    """SHA-256 of the chapter, the package's source and the kernel's ``VSA_*`` switches and compiler."""
    h = hashlib.sha256(path.read_bytes())
    for f in sorted((ROOT / "vsa").rglob("*.py")):
        h.update(f.read_bytes())
    env = kernel_env()
    h.update(repr(sorted((k, v) for k, v in env.items() if k.startswith("VSA_") or k == "CC")).encode())
    return h.hexdigest()[:24]


def execute(path: Path) -> nbformat.NotebookNode:
    """Execute ``path`` with cwd ``book/`` (once for this chapter and package); return the executed notebook.

    Raises
    ------
    NotebookFailed
        With the failing cell's source and traceback (nbclient's message).
    """
    path = Path(path).resolve()
    done = EXECUTED / f"{path.stem}-{_key(path)}.ipynb"
    if path not in _results and done.exists():
        _results[path] = nbformat.read(done, as_version=4)
    if path not in _results:
        nb = nbformat.read(path, as_version=4)
        client = nbclient.NotebookClient(
            nb, timeout=CELL_TIMEOUT, kernel_name=KERNEL, allow_errors=False,
            resources={"metadata": {"path": str(BOOK)}})
        try:
            client.execute(env=kernel_env())
            _results[path] = nb
            EXECUTED.mkdir(parents=True, exist_ok=True)
            for old in EXECUTED.glob(f"{path.stem}-*.ipynb"):
                old.unlink()
            tmp = done.with_suffix(f".{os.getpid()}.tmp")
            nbformat.write(nb, tmp)
            os.replace(tmp, done)
        except CellExecutionError as err:
            _results[path] = NotebookFailed(f"{path.name}: a cell raised\n{err}")
        except CellTimeoutError as err:
            _results[path] = NotebookFailed(
                f"{path.name}: a cell ran longer than {CELL_TIMEOUT} s\n{err}")
        except DeadKernelError as err:
            _results[path] = NotebookFailed(f"{path.name}: the kernel died\n{err}")
    result = _results[path]
    if isinstance(result, NotebookFailed):
        raise result
    return result
