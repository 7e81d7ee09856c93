# walk2roll: the two Quick-start commands and the builds that are tests.
# Everything runs inside .venv, created on first use.
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed

.PHONY: demo test test-slow test-all codegen avr avr4809 bench bench-hostile clean

# uv (from PyPI, into the venv) installs the package and its dependencies:
# about 2 s from its cache against pip's 20 s, most of which was pip
# unpacking and writing the same 350 MB one file at a time. The venv starts
# without pip (ensurepip's own install took 3 s): the interpreter's pip puts
# uv in it, or, where that interpreter has none, the venv's ensurepip does.
# --compile-bytecode (~12 s once, on 2 cores): without it the first tools
# a run starts all compile the same modules from source at once (the test
# suite's first run: ~30 s of CPU more), and a shell that sets
# PYTHONDONTWRITEBYTECODE would compile them in every process. pip is
# installed last, for `pip wheel` and for users who prefer it.
UV_REQ := 'uv>=0.4,<1'
$(STAMP): pyproject.toml
	$(PY) -m venv --without-pip $(VENV)
	$(PY) -m pip --python $(BIN)/python install -q --no-compile $(UV_REQ) 2>/dev/null \
	  || { $(BIN)/python -m ensurepip -q && $(BIN)/python -m pip install -q --no-compile $(UV_REQ); }
	$(BIN)/uv pip install -q --compile-bytecode --python $(BIN)/python -e '.[test]' pip
	touch $(STAMP)

codegen: $(STAMP)
	$(BIN)/w2r-codegen gait.yaml --diagram docs/control-diagram.mmd

# The main job: generate, build the firmware natively, let it drive the
# physics twin of gait.yaml's robot on the emulated serial device, ask it to
# roll and watch it live in the monitor; then the same request headless:
# leaves out/demo/live.csv, roll.csv and roll.mcap (with the twin's ground
# truth), roll.png, trajectory.png, film.png, roll.gif and the analysis;
# the demo runs the generator first (quietly: `make codegen` or w2r-codegen
# gait.yaml lists its summary and roundings).
demo: $(STAMP)
	$(BIN)/python -m w2r.hil.demo

# pytest-xdist with one worker more than the machine has cores: a third of
# the suite waits on emulated serial devices, Dask clusters and pseudo-
# terminals that run in real time, and the extra worker fills those waits
# (on 2 cores, one run each, the 950-test suite of then: 94 s against 114 s
# with 2 workers, 98 s with 4). Native builds and the codegen corpus's
# compiles come from the shared, content-keyed cache (~/.cache/w2r), so a fresh clone of unchanged sources
# rebuilds nothing. worksteal: a worker that runs out takes the tail of
# another's queue (tests/conftest.py puts the longest tests first, so that
# tail is short ones).
# env -u: a shell that sets PYTHONDONTWRITEBYTECODE would have every run
# compile pytest and its plugins from source again (~2 s of CPU a worker).
PYTEST = env -u PYTHONDONTWRITEBYTECODE $(BIN)/python -m pytest -q -n $$(( $$(nproc) + 1 )) --dist worksteal

# `make test` is the developer's loop: every test but those marked slow
# (pyproject.toml: over 1 s of CPU or 3 s of wall each; bench/bench_suite.py
# measures which). `make test-slow` runs the slow ones, `make test-all`
# both in one run; CI (.ci/run) runs `make test`, then `make test-slow`.
test: $(STAMP)
	$(PYTEST) -m "not slow"

test-slow: $(STAMP)
	$(PYTEST) -m slow

test-all: $(STAMP)
	$(PYTEST)

avr:
	$(MAKE) -C firmware/avr

# The real target: the firmware for the ATmega4809 as `pio run` builds it
# (platformio.ini + the board file + PlatformIO's builder scripts), against
# the real ArduinoCore-megaavr found through W2R_VENDOR or ~/.platformio.
# Prints the size line and the stack bound; fails on any error, any warning
# in our sources, or past a limit.
avr4809: $(STAMP)
	$(BIN)/python firmware/avr4809/build.py

# The big inputs of issue 27 (a 1 M-row log, a 1.5 GB capture, an hour at
# 833 Hz, a pty flood): minutes, gigabytes of temporary files; its own table.
bench-hostile: $(STAMP)
	@$(BIN)/python bench/bench_hostile.py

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
	@$(BIN)/python bench/bench_suite.py

clean:
	rm -rf $(VENV) build
