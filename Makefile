# Two entry points for a fresh machine (Python 3.11, no GPU): `make demo` and `make test`.
PYTHON ?= python3.11
VENV ?= .venv
BIN := $(VENV)/bin
# An unpinned torch would download a multi-GB CUDA build: pin the CPU build first.
TORCH := torch==2.13.0

.PHONY: venv demo test lint clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

# The packages' bytecode is compiled once, on every core (pip compiles file by file; with
# PYTHONDONTWRITEBYTECODE set, as on the CI machine, nothing else writes it and every test
# process would compile torch again). A file compileall cannot compile only goes uncached.
$(VENV)/.installed: $(BIN)/python pyproject.toml setup.py src/gym_trairl/rewards/_reward_kernel.c
	$(BIN)/python -m pip install --quiet --no-compile $(TORCH)
	$(BIN)/python -m pip install --quiet --no-compile -e ".[train,jax,distributed,render,test]"
	$(BIN)/python -m compileall -q -j 0 "$$($(BIN)/python -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')" > /dev/null || true
	touch $@

venv: $(VENV)/.installed

demo: venv
	MUJOCO_GL=egl $(BIN)/python -m gym_trairl.demo

lint: venv
	$(BIN)/ruff check src tests benchmarks scripts
	$(BIN)/ruff format --check src tests benchmarks scripts

# One pytest worker per core; the tests that share the runner's smoke suite stay on one
# (tests/conftest.py).
test: lint
	MUJOCO_GL=egl $(BIN)/python -m pytest -n auto --dist loadgroup

clean:
	rm -rf $(VENV) build src/*.egg-info .pytest_cache
