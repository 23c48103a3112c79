# The two commands of the README:  make demo   and   make test
VENV ?= .venv
PY := $(VENV)/bin/python
THREADS ?= 2

.PHONY: setup demo test test-fast docs benchmark clean

setup:
	@bash scripts/setup.sh

demo: setup
	OMP_NUM_THREADS=$(THREADS) $(VENV)/bin/useek demo --out outputs/demo

test: setup
	OMP_NUM_THREADS=1 $(PY) -m pytest -q --durations=10

test-fast: setup
	OMP_NUM_THREADS=1 $(PY) -m pytest -m "not slow"

docs: setup
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict

clean:
	rm -rf outputs .pytest_cache site
