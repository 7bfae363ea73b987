# The two commands of the README's quickstart: `make run` and `make test`.
PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
DOCS_STAMP := $(VENV)/.installed-docs

.PHONY: run test docs install clean

$(PY):
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "need $(PYTHON) on PATH"; exit 1; }
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip

$(STAMP): $(PY) pyproject.toml
	$(PY) -m pip install --quiet -e '.[all,test]'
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

# the documentation site in site/: figures from short experiment runs, then a strict build
docs: $(DOCS_STAMP)
	$(PY) docs/gen_figures.py
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict

clean:
	rm -rf $(VENV) build *.egg-info site docs/figures
