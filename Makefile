# The README's commands. Each bootstraps .venv when it is missing.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
PIP := $(PY) -m pip
STAMP := $(VENV)/.installed
export OMP_NUM_THREADS ?= 1
export MKL_NUM_THREADS ?= 1
export PYTHONUNBUFFERED := 1
# where torch comes from: PyTorch's CPU index (constraints.txt pins the version, not the build, and
# pip's default index serves a multi-GB CUDA build on Linux); empty: pip's default index
export TORCH_INDEX ?= https://download.pytorch.org/whl/cpu

.PHONY: venv test test-install test-all demo bench bench-training lint calibrate clean

$(STAMP): setup.cfg pyproject.toml constraints.txt
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PIP) install -q --upgrade pip
	$(PIP) install -q -c constraints.txt --no-deps $(if $(TORCH_INDEX),--index-url $(TORCH_INDEX)) torch
	$(PIP) install -q -c constraints.txt -e ".[tests,tune,deploy,zoo]"
	touch $(STAMP)

venv: $(STAMP)

test: $(STAMP)
	$(PY) -m ruff check swarm_gym agents tests bench zoo_configs
	$(PY) -m pytest -q -m "not slow and not install" --durations=15

# a non-editable install into a fresh virtual environment, used from outside the checkout (minutes)
test-install: $(STAMP)
	$(PY) -m pytest -q -m install tests/test_install.py --durations=10

test-all: $(STAMP)
	$(PY) -m pytest -q

lint: $(STAMP)
	$(PY) -m ruff check swarm_gym agents tests bench zoo_configs

demo: $(STAMP)
	$(PY) -m agents.cli demo --out results/demo

calibrate: $(STAMP)
	$(PY) -m swarm_gym.calibrate

bench: $(STAMP)
	$(PIP) install -q -c constraints.txt -e ".[bench]"
	$(PY) -m bench.engine
	$(PY) -m bench.envs
	$(PY) -m bench.decision_time
	$(PY) -m bench.maddpg_update
	$(PY) -m bench.threads
	$(PY) -m bench.training --quick
	$(PY) -m bench.timings

bench-training: $(STAMP)
	$(PY) -m bench.training

clean:
	rm -rf $(VENV) build *.egg-info
