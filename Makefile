# `make demo` and `make test` work on a fresh machine: they create .venv when it is missing.
VENV ?= .venv
# test processes (pytest-xdist); 2 fits the 2-core reference machine and its memory
TEST_WORKERS ?= 2
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp

.PHONY: demo test test-slow test-all install clean

$(STAMP): pyproject.toml
	@test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test,video,rerun]'
	@touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/imuhoi demo --out demo_out

# bytecode caching on even where the environment sets PYTHONDONTWRITEBYTECODE (these machines do):
# otherwise every test process and subprocess compiles the package's sources, and pytest
# re-rewrites every test module, again (collection 12-14 s -> 6-8 s per process, docs/testing.md)
PYTEST := PYTHONDONTWRITEBYTECODE= $(PY) -m pytest -q -n $(TEST_WORKERS) --dist loadfile

# the default suite: every test but those marked slow (training runs, multi-process training)
test: $(STAMP)
	$(PYTEST) -m "not slow"

# the slow tests alone
test-slow: $(STAMP)
	$(PYTEST) -m slow

# every test in one session (what CI's .ci/run runs)
test-all: $(STAMP)
	$(PYTEST)

clean:
	rm -rf demo_out .pytest_cache
