# Two commands do all the set-up (see README.md):
#   make book   install into .venv, execute every chapter (cached), write HTML to _build/html
#   make test   install into .venv, run the unit tests and every notebook (smoke sizes) on 2 cores
# Both are idempotent: a second run reinstalls nothing and re-executes nothing that is cached.

PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.i2f-installed
JOBS   ?= 2

.PHONY: install book test lock clean-book benchmark

install: $(STAMP)

$(STAMP): environment.lock pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade "pip>=23.2"
	$(PY) -m pip install --quiet -r environment.lock
	$(PY) -m pip install --quiet --no-deps --no-build-isolation -e .
	touch $@

book: $(STAMP)
	OMP_WAIT_POLICY=PASSIVE $(VENV)/bin/jupyter-book build . --config book/_config.yml --toc book/_toc.yml --builder html -W --keep-going
	@echo "Book written to _build/html/index.html"

test: $(STAMP)
	I2F_SMOKE=1 MPLBACKEND=Agg OMP_WAIT_POLICY=PASSIVE $(PY) -m pytest -n $(JOBS) --nbmake --nbmake-timeout=900 tests notebooks

# Refresh environment.lock from pyproject.toml (needs pip-tools in the venv).
lock:
	bash scripts/lock.sh

benchmark: $(STAMP)
	$(PY) benchmarks/bench_models.py

clean-book:
	rm -rf _build
