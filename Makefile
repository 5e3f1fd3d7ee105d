# bikepark: two commands do all the set-up on a fresh clone: `make paper` and `make test`.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
STAMP_TEST := $(VENV)/.installed-test

.PHONY: paper realism test lint bench grid docs clean

$(PY):
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --upgrade pip

$(STAMP): pyproject.toml | $(PY)
	$(PY) -m pip install -e .
	touch $@

$(STAMP_TEST): pyproject.toml | $(PY)
	$(PY) -m pip install -e '.[test]'
	touch $@ $(STAMP)

# The paper's benchmark from scratch: run, python-control analysis, report (PDF, PNGs,
# metrics.json) into reports/paper/, and a table of the four cases on stdout.
paper: $(STAMP)
	rm -rf runs/paper
	$(VENV)/bin/bikepark run experiments/paper.yaml --out runs/paper
	$(VENV)/bin/bikepark analyze experiments/paper.yaml --out runs/paper/analysis
	$(VENV)/bin/bikepark report runs/paper --out reports/paper

# Does the law park a real car? experiments/realism.yaml (the benchmark and a start grid
# at L = 2.7 m under limits, sampling, dead time, noise and a wrong wheelbase, one factor
# at a time) from scratch: run, then the report (PDF, PNGs, metrics.json) into
# reports/realism/.
realism: $(STAMP)
	rm -rf runs/realism
	$(VENV)/bin/bikepark run experiments/realism.yaml --out runs/realism
	$(VENV)/bin/bikepark report runs/realism --out reports/realism

test: $(STAMP_TEST)
	$(PY) -m pytest

lint: $(STAMP_TEST)
	$(PY) -m ruff check bikepark tests benchmarks

bench: $(STAMP_TEST)
	$(PY) benchmarks/bench.py

# The generated parts of the docs (the table of summary columns in docs/data.md).
docs: $(STAMP)
	$(PY) -c "from bikepark.iotools import rundir; rundir.update_docs('docs/data.md')"

# The region-of-attraction sweep (2,704 cases) and its report.
grid: $(STAMP)
	$(VENV)/bin/bikepark run experiments/grid.yaml --out runs/grid
	$(VENV)/bin/bikepark report runs/grid

clean:
	rm -rf $(VENV) runs
