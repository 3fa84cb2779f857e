# Quick start: `make demo` and `make test` each work on a fresh machine by themselves.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo fe-demo test bench fmus venv clean figures units-doc organ large xlarge live vendor-three

venv: $(STAMP)

# Reinstall when the project's own metadata changes; the editable install picks up code edits.
$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

FMU_SOURCES := $(wildcard models/*.py models/*/*.py fmus/*.py ports/*.py)
FMUS := fmus/build/CoarseMesh.fmu fmus/build/FineMesh.fmu fmus/build/HapticDevice.fmu fmus/build/Cutting.fmu

# Built again only when a source changed; `make fmus` also validates them (slow on wide ports).
$(FMUS) &: $(STAMP) $(FMU_SOURCES)
	$(VENV)/bin/norton-cosim build --no-validate

demo: $(FMUS)
	$(VENV)/bin/norton-cosim run models/systems/palpation.toml

# The organ-like sample: its mesh made by gmsh at build time, its FMUs, and a run pressing and sliding on it.
organ: $(STAMP)
	$(VENV)/bin/norton-cosim build --config models/bodies/organ.toml --out fmus/build/organ --no-validate
	$(VENV)/bin/norton-cosim run models/systems/organ.toml

# The large body (36k parent DOFs): its FMUs, and a run with the device on the wall clock.
large: $(STAMP)
	$(VENV)/bin/norton-cosim build --config models/bodies/large.toml --out fmus/build/large --no-validate
	$(VENV)/bin/norton-cosim run models/systems/large.toml --haptic-loop

# The extra-large body (100k parent DOFs): its FMUs, and a deterministic run. The first run builds its
# coarse mesh's reduced bases (about 6 minutes, 4 GB); the next reads them from the disk cache.
xlarge: $(STAMP)
	$(VENV)/bin/norton-cosim build --config models/bodies/xlarge.toml --out fmus/build/xlarge --no-validate
	$(VENV)/bin/norton-cosim run models/systems/xlarge.toml

# The paper's body on the wall clock, touched from the browser: open the address it prints.
live: $(FMUS)
	$(VENV)/bin/norton-cosim live models/systems/palpation.toml

# three.js for the live page, from the npm registry into the package (committed; run to update it).
THREE_VERSION := 0.187.0
vendor-three:
	rm -rf build/three && mkdir -p build/three
	cd build/three && npm pack --silent three@$(THREE_VERSION) && tar xzf three-$(THREE_VERSION).tgz
	cp build/three/package/build/three.module.js build/three/package/build/three.core.js \
	   build/three/package/examples/jsm/controls/OrbitControls.js build/three/package/LICENSE orchestrator/live/static/three/

# On every core (pytest-xdist), a test file per worker (its module fixtures built once), BLAS on one thread.
test: $(STAMP)
	OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 $(PY) -m pytest -q -n auto --dist loadfile

fmus: $(STAMP)
	$(VENV)/bin/norton-cosim build

figures: $(STAMP)
	$(PY) docs/draw_method.py
	$(PY) docs/draw_slide.py

units-doc: $(FMUS)
	$(VENV)/bin/norton-cosim describe $(FMUS) --units-doc --out docs/units.md

fe-demo: $(STAMP)
	$(PY) -m models.demo --out results/fe-demo

bench: $(STAMP)
	$(PY) -m pip install --quiet -e '.[test,bench]'
	$(PY) tests/benchmarks/bench_fe.py
	$(PY) tests/benchmarks/bench_coupling.py
	$(PY) tests/benchmarks/bench_realtime.py
	$(PY) tests/benchmarks/bench_organ.py

clean:
	rm -rf $(VENV) build *.egg-info
