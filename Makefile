# The two commands of the README's quickstart: `make run` and `make test`.
# Python: python3.11 if there is one, else python3 if it is 3.11 or newer (PYTHON=... overrides)
PYTHON ?= $(shell command -v python3.11 >/dev/null 2>&1 && echo python3.11 || echo python3)
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
DOCS_STAMP := $(VENV)/.installed-docs

.PHONY: run test docs install clean

$(PY):
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "need Python >= 3.11 on PATH (python3.11 or python3)"; exit 1; }
	@$(PYTHON) -c 'import sys; sys.exit(sys.version_info < (3, 11))' || { echo "need Python >= 3.11: $(PYTHON) is $$($(PYTHON) --version 2>&1)"; exit 1; }
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip

# the install compiles superr's numba kernels once for this machine (a few minutes the first
# time, one progress line per stage; seconds when they are cached), so that no run waits for them
$(STAMP): $(PY) pyproject.toml
	$(PY) -m pip install --quiet -e '.[all,test]'
	$(PY) -m superr.kernels
	@touch $(STAMP)

$(DOCS_STAMP): $(PY) pyproject.toml
	$(PY) -m pip install --quiet -e '.[all,docs]'
	@touch $(DOCS_STAMP)

install: $(STAMP)

run: $(STAMP)
	$(VENV)/bin/superr reproduce --quick

# the tests (the executed notebook and the wheel check among them), then the lint
test: $(STAMP)
	$(PY) -m pytest -q
	$(VENV)/bin/ruff check .

# the documentation site in site/: figures from short experiment runs, a strict build, then
# the check for raw markup and unrendered maths (docs/check_site.py)
docs: $(DOCS_STAMP)
	$(PY) docs/gen_figures.py
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict
	$(PY) docs/check_site.py site

clean:
	rm -rf $(VENV) build *.egg-info site docs/figures
