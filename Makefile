# walk2roll: the two Quick-start commands and the builds that are tests.
# Everything runs inside .venv, created on first use.
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed

.PHONY: demo test codegen avr bench clean

# --no-compile: pip would byte-compile all ~7000 modules of the
# dependencies (a third of a fresh clone's install); Python compiles the
# few hundred a run imports on first use and keeps them in __pycache__.
# The venv's own pip (python3 -m venv's, 23.x here) installs the editable
# package as it is; upgrading it first cost a few seconds on every clone.
$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --no-compile -e '.[test]'
	touch $(STAMP)

codegen: $(STAMP)
	$(BIN)/w2r-codegen gait.yaml --diagram docs/control-diagram.mmd

# The main job: generate, build the firmware natively, let it drive the
# physics twin of gait.yaml's robot on the emulated serial device, ask it to
# roll and watch it live in the monitor; then the same request headless:
# leaves out/demo/live.csv, roll.csv (with the twin's ground truth),
# roll.png, trajectory.png, film.png and the analysis.
demo: $(STAMP)
	$(BIN)/w2r-codegen gait.yaml
	$(BIN)/python -m w2r.hil.demo

# Both cores (pytest-xdist); native builds and the codegen corpus's compiles
# come from the shared, content-keyed cache (~/.cache/w2r), so a fresh clone
# of unchanged sources rebuilds nothing. worksteal: a worker that runs out
# takes the tail of the other's queue (tests/conftest.py puts the longest
# tests first, so that tail is short ones).
test: $(STAMP)
	$(BIN)/python -m pytest -q -n auto --dist worksteal

avr:
	$(MAKE) -C firmware/avr

# A Markdown table on stdout (paste it into the README as it is); each
# script's details and the machine's load on stderr.
bench: $(STAMP)
	@echo "| benchmark | what it times | measured | target |"
	@echo "| --- | --- | --- | --- |"
	@$(BIN)/python bench/bench_codegen.py
	@$(BIN)/python bench/bench_avr_cycles.py
	@$(BIN)/python bench/bench_hil.py
	@$(BIN)/python bench/bench_decoder.py
	@$(BIN)/python bench/bench_design.py

clean:
	rm -rf $(VENV) build
