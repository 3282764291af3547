# Two commands do all the set-up (see README.md):
#   make book   install into .venv, execute every chapter (cached), write HTML to _build/html
#               (the book profile: the paper's two experiments at the paper's sizes, the other studies at
#               book sizes; about half an hour cold on 2 cores)
#   make test   install into .venv, run the unit tests and every notebook (smoke sizes) on 2 cores
# Both are idempotent: a second run reinstalls nothing and re-executes nothing that is cached.
# The full reproduction:
#   make reproduce              every experiment at the paper's sizes and statistics, into the same cache
#                               (resumable; SCHEDULER=local:K or dask://HOST:PORT, DEVICE=cuda)
#   make book PROFILE=paper     the full-size book from that cache, into _build/paper/_build/html
# CI (.ci/run) also runs `make check-book`: the book at smoke size, built from scratch into _build/smoke
# (its own execution cache), every page opened in headless Chromium by scripts/check_book.py.

PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.i2f-installed
JOBS   ?= 2
# book | paper: the sizes of `make book` (paper: render what `make reproduce` computed); DEVICE: cpu | cuda
PROFILE   ?= $(or $(I2F_PROFILE),book)
DEVICE    ?= cpu
SCHEDULER ?=
# the paper book gets its own execution cache and HTML (the notebooks are the same files for both profiles)
BOOK_DIR  := $(if $(filter paper,$(PROFILE)),_build/paper,.)
BOOK_OUT  := $(if $(filter paper,$(PROFILE)),--path-output _build/paper,)

.PHONY: install book reproduce test lock clean-book benchmark chromium check-book

install: $(STAMP)

$(STAMP): environment.lock pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade "pip>=23.2"
	$(PY) -m pip install --quiet -r environment.lock
	$(PY) -m pip install --quiet --no-deps --no-build-isolation -e .
	touch $@

# First every experiment run of the chapters, in one pool (cached: nothing when the cache has them all), so
# no core waits for a run's last setting; then the chapters, which load those runs and fit their teaching models,
# JOBS kernels at once into Jupyter Book's execution cache (scripts/execute_chapters.py: only those not cached);
# then jupyter-book renders them (and executes any chapter that failed there, to report it).
book: $(STAMP)
	OMP_WAIT_POLICY=PASSIVE $(PY) -m i2f_tutorial.experiments reproduce --profile $(PROFILE) --device $(DEVICE) \
	  --no-progress $(if $(SCHEDULER),--scheduler $(SCHEDULER),)
	I2F_PROFILE=$(PROFILE) I2F_DEVICE=$(DEVICE) OMP_WAIT_POLICY=PASSIVE $(PY) scripts/execute_chapters.py \
	  --jobs $(JOBS) --path-output $(BOOK_DIR)
	I2F_PROFILE=$(PROFILE) I2F_DEVICE=$(DEVICE) OMP_WAIT_POLICY=PASSIVE $(VENV)/bin/jupyter-book build . \
	  --config book/_config.yml --toc book/_toc.yml --builder html -W --keep-going $(BOOK_OUT)
	@echo "Book ($(PROFILE) profile) written to $(if $(BOOK_OUT),_build/paper/,)_build/html/index.html"

# Every experiment run of the book at the paper's sizes (python -m i2f_tutorial.experiments reproduce --help);
# a bad SCHEDULER or DEVICE fails at once with one error: line (exit 2).
reproduce: $(STAMP)
	OMP_WAIT_POLICY=PASSIVE $(PY) -m i2f_tutorial.experiments reproduce --profile $(if $(filter book,$(PROFILE)),paper,$(PROFILE)) \
	  --device $(DEVICE) $(if $(SCHEDULER),--scheduler $(SCHEDULER),)

test: $(STAMP)
	I2F_SMOKE=1 MPLBACKEND=Agg OMP_WAIT_POLICY=PASSIVE $(PY) -m pytest -n $(JOBS) --nbmake --nbmake-timeout=900 tests notebooks

# Debian's Chromium for scripts/check_book.py (Playwright drives it; never `playwright install`).
CHROMIUM := /usr/bin/chromium
chromium:
	@if [ -x $(CHROMIUM) ]; then echo "chromium: $$($(CHROMIUM) --version 2>/dev/null)"; \
	else apt-get update && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends chromium; fi

# The smoke-size book in its own output folder: its execution cache is $(SMOKE_OUT)/_build/.jupyter_cache,
# never the real book's _build/.jupyter_cache. Built from scratch each time (the check must see the
# current library, not cached outputs); MPLBACKEND stays unset so the kernel's inline backend draws the
# figures (Agg would drop every figure from the book). Then every page is opened in headless Chromium.
# The build's failure (a warning under -W, a notebook error) fails the target, after the page checks
# have run on whatever HTML was written.
SMOKE_OUT  := _build/smoke
SMOKE_HTML := $(SMOKE_OUT)/_build/html
# Known upstream console errors, on every page (remove a line once its cause is fixed):
# - Sphinx 7.4's app.add_js_file(None, body=...) after builder init writes the inline script twice,
#   so sphinx-thebe's `const THEBE_JS_URL` is declared twice (the second script is the one that fails);
# - pydata-sphinx-theme logs "Got invalid theme mode: ." on a first visit when no default mode is set
#   (html_theme_options default_mode).
CHECK_BOOK_ALLOW := --allow-console "Identifier 'THEBE_JS_URL' has already been declared" \
                    --allow-console "^console error: Got invalid theme mode: \. Resetting to auto\.$$"

check-book: $(STAMP) chromium
	@rm -rf $(SMOKE_OUT)
	@start=$$(date +%s); status=0; \
	I2F_SMOKE=1 OMP_WAIT_POLICY=PASSIVE $(PY) scripts/execute_chapters.py --jobs $(JOBS) --path-output $(SMOKE_OUT); \
	I2F_SMOKE=1 OMP_WAIT_POLICY=PASSIVE $(VENV)/bin/jupyter-book build . --config book/_config.yml --toc book/_toc.yml \
	  --builder html -W --keep-going --path-output $(SMOKE_OUT) || status=$$?; \
	built=$$(date +%s); echo "== smoke book build: $$((built - start)) s (exit $$status), HTML in $(SMOKE_HTML)"; \
	$(PY) scripts/check_book.py --html $(SMOKE_HTML) --toc book/_toc.yml --timeout 300 $(CHECK_BOOK_ALLOW) || status=$$((status ? status : $$?)); \
	echo "== page checks: $$(( $$(date +%s) - built )) s; check-book total: $$(( $$(date +%s) - start )) s"; \
	exit $$status

# Refresh environment.lock from pyproject.toml (needs pip-tools in the venv).
lock:
	bash scripts/lock.sh

benchmark: $(STAMP)
	$(PY) benchmarks/bench_models.py

clean-book:
	rm -rf _build
