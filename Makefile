# Two commands do all the set-up on a fresh machine: `make run` and `make test`.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp
DOCS_STAMP := $(VENV)/.docs-stamp
PYTEST_ARGS ?= -m "not slow"
# the fast suite runs on two pytest-xdist workers, a test file to each at a time (module fixtures are built once),
# after one numba compile phase that fills the kernel cache for both (tests/kernel_warmup.py); 0: in one process
PYTEST_WORKERS ?= 2

.PHONY: run serve test test-all test-slow ci ci-deps lint docs bench clean

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --upgrade pip
	$(PY) -m pip install -e ".[dev,peer]"
	@touch $(STAMP)

# the docs extra (mkdocs, mkdocstrings), once, on top of the environment
$(DOCS_STAMP): $(STAMP)
	$(PY) -m pip install -e ".[docs]"
	@touch $(DOCS_STAMP)

run: $(STAMP)
	$(VENV)/bin/lfnet-synth $(ARGS)

# live exploration in the browser: open the address it prints (docs/serve.md)
serve: $(STAMP)
	$(VENV)/bin/lfnet-serve $(ARGS)

# pytest exits 5 when no test is collected: that is not a failure of the code
test: $(STAMP)
	$(PY) -m pytest --durations=15 -n $(PYTEST_WORKERS) --dist loadfile $(PYTEST_ARGS); rc=$$?; if [ $$rc -eq 5 ]; then echo "no tests collected"; rc=0; fi; exit $$rc

test-all: $(STAMP)
	$(PY) -m pytest

# what CI runs (.ci/run): the fast suite, the strict docs build, then the slow tests after installing what they need
# (Chromium, the real volumes: .ci/deps.sh); there a slow test that skips fails the run (tests/conftest.py,
# LFNET_NO_SLOW_SKIPS)
ci: test docs test-slow

ci-deps: $(STAMP)
	bash .ci/deps.sh $(PY)

test-slow: ci-deps
	LFNET_NO_SLOW_SKIPS=1 $(PY) -m pytest -m slow --durations=15; rc=$$?; if [ $$rc -eq 5 ]; then echo "no tests collected"; rc=0; fi; exit $$rc

# the API reference and the docs pages, offline, into site/ (open site/index.html); strict: a broken link, anchor or
# docstring reference fails the build (mkdocs.yml)
docs: $(DOCS_STAMP)
	$(VENV)/bin/mkdocs build --strict

lint: $(STAMP)
	$(VENV)/bin/ruff check . && $(VENV)/bin/ruff format --check .

bench: $(STAMP)
	$(PY) scripts/benchmark.py $(ARGS)

clean:
	rm -rf $(VENV) outputs .pytest_cache site
