# Quick start: `make demo` and `make test` each work on a fresh machine by themselves.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test bench fmus venv clean

venv: $(STAMP)

# Reinstall when the project's own metadata changes; the editable install picks up code edits.
$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(PY) -m models.demo --out results/fe-demo

test: $(STAMP)
	$(PY) -m pytest -q

fmus: $(STAMP)
	$(VENV)/bin/norton-cosim build

bench: $(STAMP)
	$(PY) -m pip install --quiet -e '.[test,bench]'
	$(PY) tests/benchmarks/bench_fe.py
	$(PY) tests/benchmarks/bench_coupling.py

clean:
	rm -rf $(VENV) build *.egg-info
