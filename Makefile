# bikepark: two commands do all the set-up on a fresh clone: `make paper` and `make test`.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
STAMP_TEST := $(VENV)/.installed-test
# The pinned versions every install takes (constraints.txt: why, and how to refresh them).
CONSTRAINTS := constraints.txt

.PHONY: paper realism test lint bench grid compare slot tune docs plugin_variant clean lock

$(PY):
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --upgrade pip

$(STAMP): pyproject.toml $(CONSTRAINTS) | $(PY)
	$(PY) -m pip install -c $(CONSTRAINTS) -e .
	touch $@

$(STAMP_TEST): pyproject.toml $(CONSTRAINTS) | $(PY)
	$(PY) -m pip install -c $(CONSTRAINTS) -e '.[test]'
	touch $@ $(STAMP)

# constraints.txt anew: the newest versions pyproject.toml admits, resolved in a scratch
# environment (its header kept).
lock:
	rm -rf .venv-lock
	$(PYTHON) -m venv .venv-lock
	.venv-lock/bin/python -m pip install -q -e '.[test]'
	{ grep '^#' $(CONSTRAINTS); .venv-lock/bin/python -m pip freeze --exclude-editable; } > $(CONSTRAINTS).new
	mv $(CONSTRAINTS).new $(CONSTRAINTS)
	rm -rf .venv-lock

# The paper's benchmark from scratch: run, python-control analysis, report (PDF, PNGs,
# metrics.json) into reports/paper/, a table of the four cases on stdout, and the clip of
# the four cases side by side, reports/paper/parking.gif (for the README).
paper: $(STAMP)
	rm -rf runs/paper
	$(VENV)/bin/bikepark run experiments/paper.yaml --out runs/paper
	$(VENV)/bin/bikepark analyze experiments/paper.yaml --out runs/paper/analysis
	$(VENV)/bin/bikepark report runs/paper --out reports/paper
	$(VENV)/bin/bikepark animate runs/paper --out reports/paper/parking.gif --size 800x450 --fps 12

# The clip of reports/realism/: the benchmark start (0, 1, 0) with forward gains on the ideal
# plant, with the steering limited to 80 degrees (parks) and to 35 degrees (diverges), and on
# the nominal car (35 deg, 25 deg/s, 2 m/s^2, 50 Hz; circles). Case ids of experiments/realism.yaml.
REALISM_CLIP := d316087a26359639 2570aef14e1951b6 096cf9bf4ec9f43f ee56152dc44af29f

# Does the law park a real car? experiments/realism.yaml (the benchmark and a start grid
# at L = 2.7 m under limits, sampling, dead time, noise and a wrong wheelbase, one factor
# at a time) from scratch: run, then the report (PDF, PNGs, metrics.json) into
# reports/realism/, and its clip reports/realism/realism.gif.
realism: $(STAMP)
	rm -rf runs/realism
	$(VENV)/bin/bikepark run experiments/realism.yaml --out runs/realism
	$(VENV)/bin/bikepark report runs/realism --out reports/realism
	$(VENV)/bin/bikepark animate runs/realism --out reports/realism/realism.gif \
		$(addprefix --case ,$(REALISM_CLIP)) --size 800x450 --fps 8 --speed 2

# The suite on both cores (pytest-xdist; a module and its fixtures stay on one worker),
# with its slowest tests listed (a new slow test gets cheaper, not skipped).
# One module alone: $(PY) -m pytest tests/test_x.py (one process).
test: $(STAMP_TEST)
	$(PY) -m pytest -n 2 --dist loadfile --durations=15

lint: $(STAMP_TEST)
	$(PY) -m ruff check bikepark tests benchmarks tools

bench: $(STAMP_TEST)
	$(PY) benchmarks/bench.py

# The generated parts of the docs (the table of summary columns in docs/data.md).
docs: $(STAMP)
	$(PY) tools/update_docs.py

# The region-of-attraction sweep (2,704 cases) and its report.
grid: $(STAMP)
	$(VENV)/bin/bikepark run experiments/grid.yaml --out runs/grid
	$(VENV)/bin/bikepark report runs/grid

# Gains of the paper's law tuned for a real car (experiments/tune_realistic.yaml) and their
# report into reports/tune_realistic/ (about 145 s of CPU: under 3 minutes on 2 cores).
tune: $(STAMP)
	rm -rf runs/tune_realistic
	$(VENV)/bin/bikepark tune experiments/tune_realistic.yaml --out runs/tune_realistic --workers 2
	$(VENV)/bin/bikepark report runs/tune_realistic --out reports/tune_realistic
	cp runs/tune_realistic/best.yaml reports/tune_realistic/best.yaml

# The paper's law against the baselines (aicardi, reeds_shepp, optimal: needs
# pip install '.[optimal]'), ideal and realistic plant, its report into reports/compare/
# (the compute-time column is wall time: it differs from machine to machine; every other
# number is reproducible) and the clip reports/compare/compare.gif: the start
# (-6, 0.5, 0) on the realistic plant under each controller (the four case ids of that
# start in the grid.real groups; they change when the spec's cases do).
COMPARE_CLIP := 93c7ddd96429a22a b2bffde332cad26d b68409460e570088 5ffb5591afb8a3ad
compare: $(STAMP)
	rm -rf runs/compare
	$(VENV)/bin/bikepark run experiments/compare.yaml --out runs/compare
	$(VENV)/bin/bikepark report runs/compare --out reports/compare
	$(VENV)/bin/bikepark animate runs/compare --out reports/compare/compare.gif \
		$(addprefix --case ,$(COMPARE_CLIP)) --size 800x450 --fps 8 --speed 2

# Parallel parking into a real slot (experiments/slot.yaml: slots of 1.1-2.0 car lengths,
# starts beside the front car; the paper's law on the ideal plant and the nominal car,
# reeds_shepp and optimal on the nominal car; needs pip install '.[optimal]'), its report
# into reports/slot/ and the clip reports/slot/slot.gif of the 1.6 L slot from x0 = 10 m
# (the four case ids of that slot and start; they change when the spec's cases do).
# The report is byte-reproducible: the measured wall times (timings.parquet) are left out
# of it, so its comparison table shows no compute time.
SLOT_CLIP := 4505bd1b683c3855 5ee6e1cbe4513b29 7af4605c56c51caf e40386eb4db9df19
slot: $(STAMP)
	rm -rf runs/slot
	$(VENV)/bin/bikepark run experiments/slot.yaml --out runs/slot
	rm runs/slot/timings.parquet
	$(VENV)/bin/bikepark report runs/slot --out reports/slot
	$(VENV)/bin/bikepark animate runs/slot --out reports/slot/slot.gif \
		$(addprefix --case ,$(SLOT_CLIP)) --size 800x450 --fps 8 --speed 2

# A controller plugin against the paper's law on the nominal car: installs the example
# distribution examples/softsteer into the venv (its entry point soft_steering), runs
# experiments/plugin_variant.yaml and writes its report into reports/plugin_variant/.
# The run's wall times (timings.parquet) stay out of the report, so that its bytes are
# the same on every machine (the comparison table's compute column shows "–").
plugin_variant: $(STAMP)
	$(PY) -m pip install --quiet --no-deps ./examples/softsteer
	rm -rf runs/plugin_variant reports/plugin_variant
	$(VENV)/bin/bikepark run experiments/plugin_variant.yaml --out runs/plugin_variant
	rm runs/plugin_variant/timings.parquet
	$(VENV)/bin/bikepark report runs/plugin_variant --out reports/plugin_variant

clean:
	rm -rf $(VENV) runs
