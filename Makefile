# mjx_reorient: every target creates and uses its own virtual environment in .venv.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
SEED ?= 0
OUT ?= out/demo

export MUJOCO_GL ?= osmesa
export PYOPENGL_PLATFORM ?= osmesa

.PHONY: install demo test test-slow format check clean system-deps

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	touch $(STAMP)

install: $(STAMP) system-deps

# Offscreen rendering needs OSMesa (Debian's libosmesa6); installed when missing and we are root.
system-deps:
	@if ! ldconfig -p | grep -q libOSMesa; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    (apt-get update -qq && apt-get install -y -qq libosmesa6) >/dev/null 2>&1 || echo "warning: could not install libosmesa6; rendering is disabled"; \
	  else echo "warning: libosmesa6 missing (apt-get install libosmesa6); rendering is disabled"; fi; \
	fi

demo: install
	$(VENV)/bin/mjx-reorient demo --seed $(SEED) --out $(OUT)

test: install
	$(PY) -m pytest -q

test-slow: install
	$(PY) -m pytest -q -m slow

format: install
	$(VENV)/bin/ruff format mjx_reorient tests experiments
	$(VENV)/bin/ruff check --fix mjx_reorient tests experiments

check: install
	$(VENV)/bin/ruff check mjx_reorient tests experiments
	$(VENV)/bin/ruff format --check mjx_reorient tests experiments

clean:
	rm -rf $(VENV) out
