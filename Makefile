# `make demo` and `make test` work on a fresh machine: they create .venv when it is missing.
VENV ?= .venv
# test processes (pytest-xdist); 2 fits the 2-core reference machine and its memory
TEST_WORKERS ?= 2
PY := $(VENV)/bin/python
# two installs, two stamps: `make demo` installs the package and what the demo uses (the video
# extra: an ffmpeg for demo.mp4); `make test` adds the test extras (torch, smplx, ...) and rerun.
# The full install also counts as the demo's, so either order works (docs/testing.md has the times)
DEMO_STAMP := $(VENV)/.installed-demo-stamp
STAMP := $(VENV)/.installed-stamp

.PHONY: demo test test-slow test-all install clean

$(DEMO_STAMP): pyproject.toml
	@test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[video]'
	@touch $(DEMO_STAMP)

$(STAMP): pyproject.toml
	@test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test,video,rerun]'
	@touch $(STAMP) $(DEMO_STAMP)

install: $(STAMP)

demo: $(DEMO_STAMP)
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
