# xsection — set-up, demo, tests, benchmarks.
# Everything installs into .venv at the repository root (Python 3.11).
PYTHON ?= $(shell command -v python3.11 2>/dev/null || command -v python3 2>/dev/null)
VENV   := .venv
VPY    := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

# -- Compatibility: the installed extension in every supported Blender (docs/blender.md) --
# One venv per bpy version, .venv-compat/<version>/, pinned by
# tests/compat/requirements-bpy-<version>.txt and made by tests/compat/venv.sh (bpy 5.2
# needs Python 3.13: from PYTHON313, PATH, pyenv or /usr/bin).
COMPAT_ALL := 4.2.23 4.5.18 5.0.1 5.2.4
COMPAT_CI  := 4.2.23 5.2.4
COMPAT_DIR := .venv-compat
COMPAT_CI_STAMPS  := $(foreach v,$(COMPAT_CI),$(COMPAT_DIR)/$(v)/.installed)
COMPAT_ALL_STAMPS := $(foreach v,$(COMPAT_ALL),$(COMPAT_DIR)/$(v)/.installed)
EXT_VERSION := $(shell sed -n 's/^__version__ *= *"\(.*\)"/\1/p' xsection_addon/__init__.py)

.PHONY: setup demo test test-compat compat-venvs fuzz bench bench-fidelity bench-speed bench-calibration bench-density \
        bench-evaluation bench-series bench-bigdata bench-import bench-splat bench-fuzz bench-real clean

setup: $(STAMP)

$(STAMP): requirements.txt
	@test -n "$(PYTHON)" || { echo "error: python3.11 not found"; exit 1; }
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info[:2] == (3, 11) else 1)' || \
	  { echo "error: $(PYTHON) is not Python 3.11 (bpy 5.0.1 needs 3.11); set PYTHON=/path/to/python3.11"; exit 1; }
	@test -x $(VPY) || $(PYTHON) -m venv $(VENV)
	$(VPY) -m pip install --quiet --disable-pip-version-check -r requirements.txt
	@touch $(STAMP)

demo: setup
	$(VPY) -m xsection_addon demo --out out

# `make test` also runs the compatibility scenario (tests/compat/) in the oldest and the
# newest supported Blender; `make test-compat` builds dist/ and runs it in all of them.
test: setup $(COMPAT_CI_STAMPS)
	XSECTION_COMPAT="$(COMPAT_CI)" $(VPY) -m pytest -q tests

# An unbounded fuzz campaign (docs/fuzzing.md); new failures become regression files in
# tests/fuzz_corpus/.  FUZZ_ARGS narrows it, e.g. FUZZ_ARGS="--commands section,info --formats ply,obj".
FUZZ_ARGS ?=
fuzz: setup
	$(VPY) -m xsection_fuzz $(FUZZ_ARGS)

# Benchmarks print their figures and rewrite their block of docs/benchmarks.md.
# `make bench` runs the ones that fit in minutes; bench-bigdata generates 15 GB and takes hours.
bench: bench-fidelity bench-splat bench-speed bench-calibration bench-density bench-evaluation bench-series \
       bench-real

bench-fidelity: setup
	$(VPY) benchmarks/fidelity.py

bench-splat: setup
	$(VPY) benchmarks/splat.py

bench-speed: setup
	$(VPY) benchmarks/speed.py --install-cloudcompare

bench-calibration: setup
	$(VPY) benchmarks/calibration.py

bench-density: setup
	$(VPY) benchmarks/density.py

bench-real: setup
	$(VPY) benchmarks/real.py

bench-evaluation: setup
	$(VPY) benchmarks/evaluation.py

bench-series: setup
	$(VPY) benchmarks/series.py

bench-fuzz: setup
	$(VPY) benchmarks/fuzz.py

bench-import: setup
	$(VPY) benchmarks/blender_import.py

bench-bigdata: setup
	$(VPY) benchmarks/bigdata.py prepare && $(VPY) benchmarks/bigdata.py run

clean:
	rm -rf out dist build bench_data

# -- Compatibility venvs and scenario (the variables are at the top) --
$(COMPAT_DIR)/%/.installed: tests/compat/requirements-bpy-%.txt tests/compat/venv.sh
	@COMPAT_DIR=$(COMPAT_DIR) sh tests/compat/venv.sh $*

compat-venvs: $(COMPAT_ALL_STAMPS)

test-compat: extension $(COMPAT_ALL_STAMPS)
	XSECTION_COMPAT="$(COMPAT_ALL)" XSECTION_COMPAT_ZIP=dist/xsection-$(EXT_VERSION)-linux_x64.zip \
	  $(VPY) -m pytest -q -rA tests/compat

# -- Blender extension: dist/xsection-<version>-<platform>.zip (docs/packaging.md) --
# `make extension EXT_PLATFORMS=linux-x64` builds just that one.
EXT_PLATFORMS ?=
EXT_ARGS := $(foreach p,$(EXT_PLATFORMS),--platform $(p))

.PHONY: wheels extension

wheels: setup
	$(VPY) tools/build_extension.py --wheels-only $(EXT_ARGS)

extension: setup
	$(VPY) tools/build_extension.py $(EXT_ARGS)
