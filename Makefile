# `make run` and `make test` set up .venv on first use; nothing else needs to be installed
# beyond Python 3.11, pip and a C compiler.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
ROS_ENV := ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
ARGS ?=

.PHONY: run test bench venv clean

venv: $(STAMP)

$(STAMP): requirements.txt requirements-ray.txt pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	# The Ray extra too: its backend's tests run with the rest.
	$(PY) -m pip install -q -r requirements.txt -r requirements-ray.txt
	# src/ on the venv's path (a .pth file): no build step, edits take effect at once.
	$(PY) -c "import os, site; open(os.path.join(site.getsitepackages()[0], 'khepera_schemas.pth'), 'w').write(os.path.abspath('src') + '\\n')"
	touch $(STAMP)

run: $(STAMP)
	$(ROS_ENV) $(PY) scripts/bringup.py foraging $(ARGS)

test: $(STAMP)
	# Bytecode of the sources, for the hundreds of processes the tests start: with
	# PYTHONDONTWRITEBYTECODE set (as on this project's development machine) each would
	# compile them again (about 0.1 s of CPU a schema process here).
	$(PY) -m compileall -q src scripts
	# Two workers (2 cores); each test module runs on a ROS domain of its own (test/conftest.py);
	# loadgroup keeps test/test_determinism.py's busy loops on one worker.
	$(ROS_ENV) $(PY) -m pytest -n 2 --dist loadgroup -m "not serial" --durations=15 $(ARGS)
	# Then the tests marked serial, alone: they clean Fast DDS's shared memory, which must not
	# happen while another test's participant starts (schema_nodes/middleware.py). Status 5
	# (ARGS selected none of them) is no failure here.
	$(ROS_ENV) $(PY) -m pytest -m serial $(ARGS); rc=$$?; [ $$rc -eq 0 ] || [ $$rc -eq 5 ]

bench: $(STAMP)
	$(ROS_ENV) $(PY) scripts/bench.py all

clean:
	rm -rf $(VENV) .pytest_cache build *.egg-info src/*.egg-info
