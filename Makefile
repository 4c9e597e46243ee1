# The single entry point.
#   make book   set up .venv, make the chapters' runs, execute every notebook (CNAP_BUDGET=quick) and build the book into _build/html
#   make test   set up .venv, make the chapters' runs, then run the unit tests in tests/ and execute every notebook under nbval, in two processes
#   make lab    set up .venv and open the chapters in JupyterLab
# Both need only Python 3.11 on the machine; everything else comes from requirements.txt.

PYTHON ?= python3.11
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

# One switch for the notebooks and the CLI alike; the book and the tests use the quick budget.
export CNAP_BUDGET ?= quick
# MuJoCo renders offscreen through EGL (Mesa), with no display.
export MUJOCO_GL ?= egl
# Quieter Jupyter: platformdirs paths (no deprecation notice), no debugger frozen-modules notice.
export JUPYTER_PLATFORM_DIRS := 1
export PYDEVD_DISABLE_FILE_VALIDATION := 1
# The book and the tests run the notebooks where nobody can move a slider: widgets render static
# (cnaplib.explorer); `make lab` leaves them live.
book test: export CNAP_STATIC_WIDGETS := 1

BOOK_ARGS := build . --config book/_config.yml --toc book/_toc.yml -W
NOTEBOOKS := notebooks book
# How many processes make the chapters' runs (sweeps/chapter-runs.sh) and run make test's pytest
# (pytest-xdist: each unit-test file, and each of two chains of notebooks, whole to one; conftest.py).
WORKERS ?= 2
PYTEST_ARGS := -m "not slow" --timeout=1800 \
	--nbval-lax --nbval-current-env --nbval-cell-timeout=600 \
	-p no:cacheprovider -ra

.PHONY: book test lab venv clean chapter-runs

# The runs the notebooks train, made first in WORKERS processes side by side: the notebooks then
# find them stored. The same result files as the notebooks would write, bit for bit.
chapter-runs: $(STAMP)
	sweeps/chapter-runs.sh $(WORKERS)

book: chapter-runs
	$(BIN)/jupyter-book $(BOOK_ARGS)
	@echo "The book is in _build/html: open _build/html/index.html"

# Unit tests and notebooks in one pytest run: nbval collects every .ipynb under notebooks/ and
# book/ and fails on any cell that raises (lax mode: outputs are not compared); the ten slowest
# items are listed at the end.
test: chapter-runs
	$(BIN)/python -m pytest $(PYTEST_ARGS) -n $(WORKERS) --durations=10 tests $(NOTEBOOKS)

# JupyterLab on the chapters, with the project's kernel: change a cell, rerun it, watch.
lab: $(STAMP)
	$(BIN)/jupyter lab notebooks

venv: $(STAMP)

# Reinstalls only when requirements.txt or pyproject.toml change (or .venv is missing).
$(STAMP): requirements.txt pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -r requirements.txt
	$(BIN)/python -m pip install -e . --no-deps
	touch $(STAMP)

clean:
	rm -rf _build .pytest_cache
