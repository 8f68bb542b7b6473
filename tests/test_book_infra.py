"""The book's teaching infrastructure, checked without building it.

Fig. 1 (:func:`vsa.plotting.ch00_introduction.fig_scheme`) and the chapters of the figure modules,
the table of contents with its back matter (``book/make_toc.py``), the glossary and the
bibliography (every code name of the glossary exists in the package, every citation and glossary
reference of the chapters resolves), the configuration of the extensions (sphinx-exercise,
sphinxcontrib-bibtex, numbered figures), the teaching checks of ``book/check_render.py`` on a
page made here, and chapter 0.
``tests/test_book_build.py`` builds and renders the book itself.
"""
from __future__ import annotations

import dataclasses
import importlib
import importlib.metadata
import json
import re
import subprocess
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import yaml  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
BOOK = ROOT / "book"
CITE_RE = re.compile(r"\{cite(?::\w+)?\}`([^`]+)`")
TERM_RE = re.compile(r"\{term\}`([^`]+)`")


def _book_module(name: str):
    sys.path.insert(0, str(BOOK))
    try:
        return importlib.import_module(name)
    finally:
        sys.path.remove(str(BOOK))


def _without_literals(text: str) -> str:
    """Markdown without what is shown literally: ````-fenced examples and ``code`` spans."""
    text = re.sub(r"^(`{4,})[^\n]*\n.*?^\1\s*$", "", text, flags=re.S | re.M)
    return re.sub(r"``.+?``", "", text, flags=re.S)


def _book_texts() -> dict[str, str]:
    """The Markdown of every page (the notebooks' Markdown cells, the .md files), literals out."""
    texts = {}
    for path in sorted(BOOK.glob("*.ipynb")):
        nb = json.loads(path.read_text(encoding="utf-8"))
        texts[path.name] = "\n".join("".join(c["source"]) for c in nb["cells"]
                                     if c["cell_type"] == "markdown")
    for path in sorted(BOOK.glob("*.md")):
        texts[path.name] = path.read_text(encoding="utf-8")
    return {name: _without_literals(text) for name, text in texts.items()}


# ----------------------------------------------------------------------------- Fig. 1

def _resolve(dotted: str):
    """Import ``vsa.module...`` and follow the attributes of a dotted name."""
    parts = dotted.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        for attr in parts[i:]:
            obj = getattr(obj, attr)
        return obj
    raise ImportError(dotted)


def test_fig_scheme_draws_every_stage_with_its_code():
    from vsa.plotting.ch00_introduction import PLANT_CODE, STAGES, fig_scheme

    fig = fig_scheme()
    try:
        texts = [t.get_text() for t in fig.axes[0].texts]
        joined = " ".join(texts)
        for i, stage in enumerate(STAGES):
            assert f"{i + 1}  {stage.title}" in texts
            assert stage.equations in texts
            for line in stage.what:
                assert line in texts
            for name in stage.code:      # long names are split over two lines at the last dot
                assert name in joined.replace(". ", "."), name
        assert " · ".join(PLANT_CODE) in texts
        assert any("measured state" in t for t in texts)
        assert any("reference" in t for t in texts)
        assert len(fig.axes[0].patches) >= len(STAGES) + 2  # stages, memory, plant, arrows
    finally:
        plt.close(fig)


def test_fig_scheme_names_code_that_exists_and_slmpc_runs_it_in_that_order(monkeypatch):
    """Each stage's functions exist, and one SLMPC.control call runs them, in STAGES' order, each from
    the stage method the figure names (the functions recorded as called, inside which method)."""
    import vsa.core.slmpc as slmpc
    from vsa.core.model import VSAModel
    from vsa.plotting.ch00_introduction import PLANT_CODE, STAGES

    for name in PLANT_CODE:
        assert callable(_resolve(name)), name
    methods, calls = [], []

    def in_method(method, fn):
        def wrapper(self, *args, **kwargs):
            methods.append(method)
            try:
                return fn(self, *args, **kwargs)
            finally:
                methods.pop()
        return wrapper

    def recorded(name, fn):
        def wrapper(*args, **kwargs):
            calls.append((name, methods[-1]))
            return fn(*args, **kwargs)
        return wrapper

    for stage in STAGES:
        monkeypatch.setattr(slmpc.SLMPC, stage.method, in_method(stage.method, getattr(slmpc.SLMPC, stage.method)))
        for name in stage.code:
            assert callable(_resolve(name)), name
            owner, attr = name.rsplit(".", 1)
            if isinstance(_resolve(owner), type):                 # a method: patched on its class
                monkeypatch.setattr(_resolve(owner), attr, recorded(name, getattr(_resolve(owner), attr)))
            else:                                                # a function: where SLMPC looks it up
                assert getattr(slmpc, attr) is _resolve(name), name
                monkeypatch.setattr(slmpc, attr, recorded(name, getattr(slmpc, attr)))
    model = VSAModel()
    x0, u0 = model.initial_state()
    mpc = slmpc.SLMPC(model)
    mpc.control(x0, u0, np.tile([x0[0] + 0.1, 0.0], (mpc.horizon, 1)))
    first_calls = list(dict.fromkeys(calls))                     # in order, each (name, method) once
    assert first_calls == [(name, stage.method) for stage in STAGES for name in stage.code], first_calls


def test_fig_scheme_without_code():
    from vsa.plotting.ch00_introduction import STAGES, fig_scheme

    fig = fig_scheme(show_code=False, figsize=(8, 5))
    try:
        texts = " ".join(t.get_text() for t in fig.axes[0].texts)
        assert "vsa." not in texts
        assert all(stage.title in texts for stage in STAGES)
        assert tuple(fig.get_size_inches()) == (8.0, 5.0)
    finally:
        plt.close(fig)


def _code(path: Path) -> str:
    nb = json.loads(path.read_text(encoding="utf-8"))
    return "\n".join("".join(c["source"]) for c in nb["cells"] if c["cell_type"] == "code")


def test_each_figure_module_names_its_chapter_and_the_chapter_draws_from_it():
    """``vsa/plotting/chNN_*.py`` says ``Book chapter: book/NN_*.ipynb``; that chapter imports the module."""
    modules = sorted((ROOT / "vsa" / "plotting").glob("ch*.py"))
    assert len(modules) >= 15
    for path in modules:
        mod = importlib.import_module(f"vsa.plotting.{path.stem}")
        chapter = re.search(r"Book chapter: ``book/([^`]+\.ipynb)``", mod.__doc__)
        assert chapter and chapter.group(1).split("_")[0] == path.stem[2:].split("_")[0], path.name
        code = _code(BOOK / chapter.group(1))
        assert re.search(rf"from vsa\.plotting(\.{path.stem} import| import .*\b{path.stem}\b)", code), \
            (path.name, chapter.group(1))


# ----------------------------------------------------------------------------- make_toc

def _fake_book(tmp_path: Path, names: list[str]) -> Path:
    for name in names:
        (tmp_path / name).write_text("{}" if name.endswith(".ipynb") else "# page\n",
                                     encoding="utf-8")
    return tmp_path


def test_make_toc_orders_chapters_and_appends_the_back_matter(tmp_path):
    make_toc = _book_module("make_toc")
    book = _fake_book(tmp_path, ["11b_estimation.ipynb", "00_introduction.ipynb",
                                 "11_emulation.ipynb", "02_linearization.ipynb",
                                 "bibliography.md", "glossary.md", "notes.md", "x_01.ipynb"])
    stems = make_toc.chapters(book)
    assert stems == ["00_introduction", "02_linearization", "11_emulation", "11b_estimation"]
    back = make_toc.back_matter(book)
    assert back == ["glossary", "bibliography"]            # make_toc.BACK_MATTER's order
    toc = yaml.safe_load(make_toc.toc_text(stems, back))
    assert toc["root"] == "00_introduction"
    assert [e["file"] for e in toc["chapters"]] == stems[1:] + back


def test_make_toc_lists_only_back_matter_that_exists(tmp_path):
    make_toc = _book_module("make_toc")
    book = _fake_book(tmp_path, ["00_introduction.ipynb", "bibliography.md"])
    assert make_toc.back_matter(book) == ["bibliography"]
    toc = yaml.safe_load(make_toc.toc_text(make_toc.chapters(book), make_toc.back_matter(book)))
    assert toc["chapters"] == [{"file": "bibliography"}]
    only_root = yaml.safe_load(make_toc.toc_text(["00_introduction"]))
    assert "chapters" not in only_root


def test_make_toc_check_mode_on_a_copy(tmp_path):
    book = _fake_book(tmp_path, ["00_introduction.ipynb", "01_model.ipynb", "glossary.md"])
    script = str(BOOK / "make_toc.py")
    run = [sys.executable, script, "--book", str(book)]
    assert subprocess.run([*run, "--check"], capture_output=True).returncode == 1  # no toc yet
    subprocess.run(run, check=True, capture_output=True)
    assert subprocess.run([*run, "--check"], capture_output=True).returncode == 0
    assert "glossary" in (book / "_toc.yml").read_text(encoding="utf-8")
    (book / "bibliography.md").write_text("# Bibliography\n", encoding="utf-8")
    assert subprocess.run([*run, "--check"], capture_output=True).returncode == 1  # stale


def test_book_toc_has_the_back_matter_last():
    toc = yaml.safe_load((BOOK / "_toc.yml").read_text(encoding="utf-8"))
    files = [e["file"] for e in toc["chapters"]]
    assert files[-2:] == ["glossary", "bibliography"]


# ----------------------------------------------------------------------------- glossary

def glossary_terms() -> list[str]:
    """The terms of the {glossary} blocks of book/glossary.md (the unindented lines)."""
    text = (BOOK / "glossary.md").read_text(encoding="utf-8")
    terms = []
    for block in re.findall(r"```\{glossary\}\n(.*?)\n```", text, re.S):
        terms += [line.strip() for line in block.splitlines()
                  if line.strip() and not line.startswith((" ", "\t", ":"))]
    return terms


def test_glossary_has_the_symbols_the_issue_asks_for():
    terms = set(glossary_terms())
    wanted = {"x", "x_D", "𝒦", "𝕂", "K", "K_d", "ubar", "δ_i", "δu", "A_c", "B_c", "A_d",
              "B_d", "P", "H", "E", "P_x", "H_x", "E_x", "Δ", "G_Δ", "W_Δ", "Q", "R", "n_p",
              "Ts", "NEE", "ψ1", "ζ1", "θ1", "θ2"}
    assert wanted <= terms, sorted(wanted - terms)


def test_glossary_terms_are_unique():
    terms = glossary_terms()
    lower = [t.lower() for t in terms]
    assert len(set(lower)) == len(lower), sorted({t for t in lower if lower.count(t) > 1})


@pytest.fixture(scope="module")
def instances():
    """Objects whose instance attributes the glossary names, keyed by their short names."""
    from vsa.core.controller import Diagnostics
    from vsa.core.linearize import linearize
    from vsa.core.model import VSAModel
    from vsa.core.params import VSAParams
    from vsa.core.slmpc import SLMPC, SLMPCSettings

    model = VSAModel()
    x0, u0 = model.initial_state()
    mpc = SLMPC(model)
    mpc.control(x0, u0, np.tile([x0[0], 0.0], (mpc.horizon, 1)))
    return {"SLMPC": mpc, "SLMPCSettings": SLMPCSettings(), "VSAModel": model, "model": model,
            "VSAParams": VSAParams(), "AffineModel": linearize(model, x0, u0),
            "DenseQP": mpc.last_qp, "QPLayout": mpc.layout, "Diagnostics": Diagnostics()}


def _attr(obj, attr: str, instances: dict):
    if hasattr(obj, attr):
        return getattr(obj, attr)
    if isinstance(obj, type):
        inst = next((i for i in instances.values() if isinstance(i, obj)), None)
        if inst is not None and hasattr(inst, attr):
            return getattr(inst, attr)
        if dataclasses.is_dataclass(obj) and attr in {f.name for f in dataclasses.fields(obj)}:
            return None                      # a field without a default: exists, not checkable
    raise AttributeError(f"{obj!r} has no attribute {attr!r}")


def _glossary_code_names() -> list[str]:
    lines = (BOOK / "glossary.md").read_text(encoding="utf-8").splitlines()
    text = "\n".join(line for line in lines if not line.startswith("```"))  # no fences
    text = re.sub(r"\{[^}]+\}`[^`]*`", "", text)                        # no roles
    names = []
    for code in re.findall(r"`([^`\n]+)`", text):
        m = re.match(r"^([A-Za-z_]\w*(?:\.\w+)+)", code)
        if m:
            names.append(m.group(1))
    return names


def _follow(name: str, instances: dict):
    """The object a glossary code name points to (``vsa.mod.attr...`` or ``Short.attr...``)."""
    parts = name.split(".")
    if parts[0] in instances:
        obj, rest = instances[parts[0]], parts[1:]
    else:
        for i in range(len(parts), 0, -1):
            try:
                obj, rest = importlib.import_module(".".join(parts[:i])), parts[i:]
                break
            except ImportError:
                continue
        else:
            raise ImportError(name)
    for attr in rest:
        obj = _attr(obj, attr, instances)
    return obj


def test_glossary_code_names_exist(instances):
    """Every ``vsa.x.y`` / ``Class.attr`` the glossary names is in the package."""
    names = [n for n in _glossary_code_names()
             if n.split(".")[0] == "vsa" or n.split(".")[0] in instances]
    missing = []
    for name in names:                        # expressions such as pred.E or np.tile: skipped
        try:
            _follow(name, instances)
        except (AttributeError, ImportError) as err:
            missing.append(f"{name}: {err}")
    assert not missing, missing
    assert len(names) >= 40, len(names)      # the glossary names the code of its symbols


# ----------------------------------------------------------------------------- bibliography

def test_references_bib_parses_and_has_the_works_the_book_needs():
    from pybtex.database import parse_file

    bib = parse_file(str(BOOK / "references.bib"))
    keys = set(bib.entries)
    wanted = {"zhakatayev2017slmpc", "zhakatayev2015nmpc", "baimyshev2016reaction",
              "ferreau2014qpoases", "houska2011acado", "diehl2005rti", "rawlings2017mpc",
              "arnstrom2022daqp", "frison2020hpipm", "andersson2019casadi", "waechter2006ipopt",
              "pannocchia2003offsetfree", "muske2002disturbance", "simon2006estimation"}
    assert wanted <= keys, sorted(wanted - keys)
    for key, entry in bib.entries.items():
        assert entry.persons.get("author"), key
        assert entry.fields.get("title") and entry.fields.get("year"), key
    paper = bib.entries["zhakatayev2017slmpc"]
    assert [p.last_names[0] for p in paper.persons["author"]] == [
        "Zhakatayev", "Rakhim", "Adiyatov", "Baimyshev", "Varol"]
    assert paper.fields["year"] == "2017"


def test_every_citation_and_glossary_reference_resolves():
    from pybtex.database import parse_file

    keys = set(parse_file(str(BOOK / "references.bib")).entries)
    terms = {t.lower() for t in glossary_terms()}
    bad = []
    for page, text in _book_texts().items():
        for group in CITE_RE.findall(text):
            bad += [f"{page}: cite {k.strip()}" for k in group.split(",") if k.strip() not in keys]
        for ref in TERM_RE.findall(text):
            target = re.search(r"<([^>]+)>\s*$", ref)
            term = (target.group(1) if target else ref).strip()
            if term.lower() not in terms:
                bad.append(f"{page}: term {term}")
    assert not bad, bad


def test_bibliography_page_prints_the_bib_file():
    text = (BOOK / "bibliography.md").read_text(encoding="utf-8")
    assert "```{bibliography}" in text


# ----------------------------------------------------------------------------- configuration

def test_config_enables_exercises_bibliography_and_numbered_figures():
    config = yaml.safe_load((BOOK / "_config.yml").read_text(encoding="utf-8"))
    assert "sphinx_exercise" in config["sphinx"]["extra_extensions"]
    assert config["bibtex_bibfiles"] == ["references.bib"]
    sphinx = config["sphinx"]["config"]
    assert sphinx["bibtex_reference_style"] == "author_year"
    assert sphinx["numfig"] is True
    assert sphinx["numfig_format"]["figure"].startswith("Fig.")
    for tag in ("remove-input", "remove-output", "remove-cell", "hide-input"):
        assert tag in (BOOK / "_config.yml").read_text(encoding="utf-8")


def test_book_extensions_are_pinned_and_installed():
    pins = dict(line.split("==") for line in (ROOT / "environment.txt").read_text().split()
                if "==" in line)
    for dist in ("sphinx-exercise", "sphinxcontrib-bibtex", "Sphinx", "jupyter-book", "myst-nb"):
        assert dist in pins, dist
        assert importlib.metadata.version(dist) == pins[dist], dist


# ----------------------------------------------------------------------------- render check

PAGE = """<html><body><main>
<figure id="fig-a"><img src="a.png"><figcaption><p><span class="caption-number">Fig. 3 </span>
<span class="caption-text">A caption.</span></p></figcaption></figure>
<figure><img src="b.png"></figure>
<div class="exercise admonition" id="ex-1"><p>Task</p></div>
<div class="solution dropdown admonition toggle toggle-hidden"><p>Folded</p></div>
<div class="solution admonition"><p>Open</p></div>
</main></body></html>"""


def test_check_render_counts_captions_exercises_and_folded_solutions():
    from bs4 import BeautifulSoup

    check_render = _book_module("check_render")
    counts = check_render.count_teaching(BeautifulSoup(PAGE, "html.parser"))
    assert counts == {"captions": 1, "exercises": 1, "solutions": 2, "solutions_folded": 1}
    empty = check_render.count_teaching(BeautifulSoup("<main><p>text</p></main>", "html.parser"))
    assert empty == {"captions": 0, "exercises": 0, "solutions": 0, "solutions_folded": 0}


def test_check_render_teaching_chapters_are_chapters_of_the_book():
    check_render = _book_module("check_render")
    make_toc = _book_module("make_toc")
    lists = check_render.TEACHING_CHAPTERS
    assert set(lists) == {"captions", "exercises"}
    stems = set(make_toc.chapters(BOOK))
    for kind, pages in lists.items():
        assert set(pages) <= stems, (kind, sorted(set(pages) - stems))
    assert "00_introduction" in lists["captions"]


# ----------------------------------------------------------------------------- chapter 0

def _intro() -> tuple[str, list[dict]]:
    nb = json.loads((BOOK / "00_introduction.ipynb").read_text(encoding="utf-8"))
    md = "\n".join("".join(c["source"]) for c in nb["cells"] if c["cell_type"] == "markdown")
    return md, nb["cells"]


def test_intro_shows_fig_scheme_as_a_numbered_figure():
    md, cells = _intro()
    assert re.search(r"```\{glue:figure\} fig-00-scheme\n:name: fig-00-scheme\n", md)
    glue_cells = [c for c in cells if c["cell_type"] == "code"
                  and 'glue("fig-00-scheme"' in "".join(c["source"])]
    assert len(glue_cells) == 1
    tags = set(glue_cells[0]["metadata"].get("tags", []))
    assert {"remove-input", "remove-output"} <= tags
    assert "fig_scheme()" in "".join(glue_cells[0]["source"])


def test_intro_teaching_form():
    md, _ = _intro()
    headings = re.findall(r"^## (.+)$", md, re.M)
    assert headings[0] == "Learning goals" and headings[-1] == "Take-aways", headings
    assert "How to read this book" in headings
    assert "do not exist yet" not in md
    assert CITE_RE.search(md) and TERM_RE.search(md)
    assert "```{exercise}" in md and ":class: dropdown" in md
    for tag in ("remove-input", "hide-input", "remove-cell"):
        assert tag in md                       # the hidden-cell convention is explained


def test_intro_chapter_table_comes_from_the_files():
    """The chapter list is computed from make_toc.chapters, not typed (so 11b appears)."""
    md, cells = _intro()
    assert "```{glue:md} chapter-table" in md
    src = "\n".join("".join(c["source"]) for c in cells if c["cell_type"] == "code")
    assert "make_toc.chapters(" in src
    assert "| 1 `01_model`" not in md           # the old typed table is gone
