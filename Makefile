# The two commands of the quick start are `make demo` and `make test`; both run `make setup` first.
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.isac-installed
# the tests also train and export the picture network (the build-only extra): PyTorch's CPU build, 2.13.0 as this
# machine kind keeps it on disk (an unpinned torch would take a CUDA build of several GB)
BUILD_STAMP := $(VENV)/.isac-build-installed
export MUJOCO_GL ?= osmesa
export PYOPENGL_PLATFORM ?= osmesa
# small matrices everywhere: threaded BLAS only fights over the cores
export OPENBLAS_NUM_THREADS ?= 1
export OMP_NUM_THREADS ?= 1

.PHONY: setup demo test test-fast bench docs clean

setup: $(STAMP)

$(STAMP): pyproject.toml sim/pyproject.toml bodies/arm7/pyproject.toml skills/handwriting/pyproject.toml skills/writing/pyproject.toml skills/gesture/pyproject.toml skills/letters/pyproject.toml tests/skill_echo/pyproject.toml scripts/system-deps.sh
	bash scripts/system-deps.sh
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test,bench,view]' -e sim -e bodies/arm7 -e skills/handwriting -e skills/writing -e skills/gesture -e skills/letters -e tests/skill_echo
	touch $(STAMP)

$(BUILD_STAMP): $(STAMP) skills/handwriting/pyproject.toml
	$(PY) -m pip install --quiet 'torch==2.13.0'
	$(PY) -m pip install --quiet -e 'skills/handwriting[build]'
	touch $(BUILD_STAMP)

demo: setup
	$(VENV)/bin/isac demo

# pytest exits 5 when it collected no test: make then fails, as it must. Two workers, whole files each (a
# module's shared group stays on one): most of a group test's time is waiting on its agents, so two run side by
# side in about the wall time of one on two cores (serial: 612 s, two workers: 452 s, on this 2-core machine).
TEST_WORKERS ?= 2
test: setup $(BUILD_STAMP)
	$(PY) -m pytest -ra --durations=15 -n $(TEST_WORKERS) --dist loadfile

test-fast: setup
	$(PY) -m pytest -ra -m "not slow"

bench: setup
	$(VENV)/bin/isac bench all --out bench-out

docs: setup
	$(VENV)/bin/isac docs blackboard

clean:
	rm -rf $(VENV) isac-data bench-out
