# bikepark: two commands do all the set-up on a fresh clone: `make paper` and `make test`.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
STAMP_TEST := $(VENV)/.installed-test

.PHONY: paper test lint bench clean

$(PY):
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --upgrade pip

$(STAMP): pyproject.toml | $(PY)
	$(PY) -m pip install -e .
	touch $@

$(STAMP_TEST): pyproject.toml | $(PY)
	$(PY) -m pip install -e '.[test]'
	touch $@ $(STAMP)

paper: $(STAMP)
	$(VENV)/bin/bikepark paper

test: $(STAMP_TEST)
	$(PY) -m pytest

lint: $(STAMP_TEST)
	$(PY) -m ruff check bikepark tests benchmarks

bench: $(STAMP_TEST)
	$(PY) benchmarks/bench.py

clean:
	rm -rf $(VENV) runs
