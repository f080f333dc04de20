# depthseg developer tasks. `make demo` and `make test` work on a fresh machine: they create .venv first.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: venv test demo lint bench gpu-check clean

venv: $(STAMP)

$(STAMP): requirements-dev.txt pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet -r requirements-dev.txt
	$(PY) -m pip install --quiet --no-deps --no-build-isolation -e .
	touch $(STAMP)

test: venv
	$(PY) -m ruff check .
	$(PY) -m pytest -q

demo: venv
	$(PY) -m depthseg demo --out runs/demo

lint: venv
	$(PY) -m ruff check .

bench: venv
	$(PY) bench/run_all.py

# the CUDA path in one command (AMP, channels-last, torch.compile, torchrun, deterministic); CPU rows without CUDA
gpu-check: venv
	$(PY) bench/gpu_check.py

clean:
	rm -rf runs/demo .pytest_cache .ruff_cache
