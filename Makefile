# The two set-up commands of the README.  Both create (or update) .venv in the
# repo root from constraints.txt; nothing else needs installing by hand.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: reproduce test system-deps clean

$(STAMP): pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade "pip>=24"
	$(PY) -m pip install --quiet -c constraints.txt -e ".[test,rl,ray,data,postgres]"
	touch $(STAMP)

# Mesa's EGL/OSMesa libraries for offscreen rendering (apt-get, when root and missing).
system-deps:
	@bash scripts/install_system_deps.sh

reproduce: $(STAMP) system-deps
	MUJOCO_GL=$${MUJOCO_GL:-egl} $(VENV)/bin/puma560 reproduce

# The suite on every core (pytest-xdist; PYTEST_WORKERS=0 runs it in this process).
PYTEST_WORKERS ?= auto
test: $(STAMP) system-deps
	MUJOCO_GL=$${MUJOCO_GL:-egl} $(PY) -m pytest -n $(PYTEST_WORKERS) --durations=15 $(PYTEST_ARGS)

clean:
	rm -rf $(VENV) results .pytest_cache
