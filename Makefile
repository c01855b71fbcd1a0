# Developer and CI entry points. Installs are idempotent: a stamp file is remade only when pyproject.toml
# (or the venv's interpreter) is newer than the last install. `make render` installs what rendering needs,
# `make test` adds the test extras (pytest, matplotlib, dask), each with its own stamp.

PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
TEST_STAMP := $(VENV)/.installed-test
PIP := $(BIN)/python -m pip install --disable-pip-version-check --quiet

.PHONY: venv install render test bench chart data scenes

venv: $(BIN)/python

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

install: $(STAMP)

$(STAMP): pyproject.toml $(BIN)/python
	$(PIP) -e .
	touch $@

$(TEST_STAMP): pyproject.toml $(BIN)/python
	$(PIP) -e '.[test]'
	touch $@

# Renders the example scene to the output.path it names; the CLI creates that file's folder.
render: install
	$(BIN)/fdrender scenes/marschner_lobb.toml
	@echo "fdrender is $(BIN)/fdrender; put it on PATH with: . $(BIN)/activate"

# The real-data tests skip (saying so) where `make data` could not put the scans in data/.
test: $(TEST_STAMP)
	-@$(MAKE) --no-print-directory data
	$(BIN)/python -m pytest -q

# Real scans for the example scenes and their tests, from Debian packages (never downloaded at run time,
# never copied into the repository): links in data/ (git-ignored) to the files the packages install.
# Installs the packages when root and they are missing, as .ci/run does; otherwise says which to install.
DATA_PACKAGES := invesalius-examples mricron-data libvolpack1-dev
DATA_FILES := /usr/share/doc/invesalius-examples/examples/Cranium.inv3 /usr/share/mricron/templates/ch2.nii.gz \
	/usr/share/doc/libvolpack1-dev/examples/brainsmall.den

data:
	@missing=$$(command -v dpkg-query >/dev/null && for p in $(DATA_PACKAGES); do \
		dpkg-query -W -f='$${Status}' $$p 2>/dev/null | grep -q "install ok installed" || echo $$p; done); \
	if [ -n "$$missing" ] && [ "$$(id -u)" -eq 0 ]; then \
		apt-get update && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends $$missing; \
	fi
	@mkdir -p data
	@for f in $(DATA_FILES); do \
		if [ -f "$$f" ]; then ln -sf "$$f" data/; else \
			echo "data: $$f is missing: apt-get install $(DATA_PACKAGES)" >&2; exit 1; fi; \
	done
	@echo "data: $$(ls data | tr '\n' ' ')in data/"

# Renders the real-data example scenes to out/ (CI runs them through tests/test_real_volumes.py).
scenes: install data
	for s in scenes/ct_head_bone.toml scenes/ct_head_skin.toml scenes/mri_head.toml; do $(BIN)/fdrender "$$s" || exit 1; done

# The bench extra (vtk, only for the speed table's ray caster) and the Debian libraries its wheel renders
# offscreen with (EGL, Mesa's software OpenGL), installed as .ci/run installs packages: those missing, when
# root. Either may fail: the speed table then says VTK is not available, and the rest still runs.
BENCH_STAMP := $(VENV)/.installed-bench
BENCH_PACKAGES := libegl1 libegl-mesa0 libgl1-mesa-dri

$(BENCH_STAMP): pyproject.toml $(BIN)/python
	@missing=$$(command -v dpkg-query >/dev/null && for p in $(BENCH_PACKAGES); do \
		dpkg-query -W -f='$${Status}' $$p 2>/dev/null | grep -q "install ok installed" || echo $$p; done); \
	if [ -n "$$missing" ]; then \
		if [ "$$(id -u)" -eq 0 ]; then \
			apt-get update && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends $$missing \
				|| echo "bench: could not install $$missing; VTK may not render" >&2; \
		else \
			echo "bench: missing $$missing (VTK renders offscreen with them; install as root)" >&2; \
		fi; \
	fi
	$(PIP) -e '.[test,bench]' && touch $@ \
		|| echo "bench: could not install the bench extra (vtk); the speed table will say so" >&2

# Benchmarks (not timed tests): a 256^3 orbit as one process per frame, warm cache vs --no-cache, peak
# memory against volume size and --memory-limit, and the speed of scenes S1-S3 against the FFT lower bound
# and VTK's CPU ray caster. Prints the tables and writes bench/results/*.md.
bench: install $(BENCH_STAMP)
	$(BIN)/python bench/run.py

# The accuracy-against-speed chart, the paper's experiments and the stability report (bench/results/);
# the charts are drawn with matplotlib, which the test extras install.
chart: $(TEST_STAMP)
	$(BIN)/fdrender bench accuracy
	$(BIN)/fdrender bench paper
	$(BIN)/fdrender bench stability
