# Entry points. Each target creates .venv from environment.txt on first use (or when
# environment.txt / pyproject.toml are newer than the venv), then does its job.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
OUT    ?= results

SHELL := /bin/bash
.SHELLFLAGS := -o pipefail -ec
# pip prints a warning per package about this machine's unused local index folders
QUIET_PIP := 2>&1 | { grep -v "^WARNING: Location '" || true; }

export MPLBACKEND := Agg
export OMP_NUM_THREADS := 1
export OPENBLAS_NUM_THREADS := 1
export MKL_NUM_THREADS := 1

.PHONY: venv figures test test-fast book book-check lab benchmark readme clean-notebooks clean

venv: $(STAMP)

$(STAMP): environment.txt pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -r environment.txt $(QUIET_PIP)
	$(PY) -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e . $(QUIET_PIP)
	$(PY) -m ipykernel install --sys-prefix --name python3 >/dev/null
	touch $(STAMP)

## figures: run the paper's experiment and write figures/ (Figs. 3-4 and the others)
figures: $(STAMP)
	$(PY) -m vsa reproduce --out $(OUT) --figures figures

LINT := $(VENV)/bin/ruff check vsa tests benchmarks tools book/make_toc.py book/check_render.py

## test-fast: the edit loop: lint and the package tests that take seconds, on two workers
##            (no long closed loop, no chapter executed, no book built)
test-fast: $(STAMP)
	$(LINT)
	$(PY) -m pytest -n 2 -q -m "not slow and not notebook"

## test: the whole suite: lint, every package test, every book chapter executed (fast mode,
##       two kernels at a time), the book built from them and rendered
test: $(STAMP)
	$(LINT)
	$(PY) -m pytest -n 2 -q -m "not notebook"
	$(PY) -m pytest -n 2 -q -m notebook tests/test_notebooks.py
	$(PY) -m pytest -q -m notebook tests/test_book_build.py
	@command -v chromium >/dev/null || echo "note: the rendered-book check was SKIPPED: chromium is not \
	installed (apt-get install -y chromium enables it; .ci/run installs it)"

## book: execute every chapter and build the HTML book into book/_build/html
##       (a cell that raises fails the build; `VSA_FAST=1 make book` for the fast mode).
##       The kernels use matplotlib's inline backend (headless too): with Agg no figure shows.
book: $(STAMP)
	$(PY) book/make_toc.py
	MPLBACKEND=module://matplotlib_inline.backend_inline \
	  $(VENV)/bin/jupyter-book build book --all --warningiserror --keep-going

## book-check: render the chapters in headless Chromium, check math/figures/code in the DOM,
##             screenshots into book/_build/screenshots/ (needs: apt-get install -y chromium)
book-check: $(STAMP)
	test -f book/_build/html/index.html || $(MAKE) book
	$(PY) book/check_render.py --html book/_build/html --out book/_build/screenshots

## lab: JupyterLab on the book's notebooks (a live kernel: the sliders of chapter 14 work there)
lab: $(STAMP)
	$(VENV)/bin/jupyter lab book/

## benchmark: the real-time numbers (README): controllers vs the bare QP solve, the cost
##            against the horizon per formulation, the SLMPC step by stage
benchmark: $(STAMP)
	$(PY) benchmarks/bench_realtime.py
	$(PY) benchmarks/bench_horizon.py
	$(PY) benchmarks/bench_slmpc.py

## readme: the README's "Measured here" table from results/results.json (after make figures)
readme: $(STAMP)
	$(PY) tools/readme_results.py

clean-notebooks: $(STAMP)
	$(PY) -m nbstripout --keep-id book/*.ipynb

clean:
	rm -rf $(VENV) $(OUT) book/_build
