# mjx_reorient: every target creates and uses its own virtual environment in .venv.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
SEED ?= 0
OUT ?= out/demo

export MUJOCO_GL ?= osmesa
export PYOPENGL_PLATFORM ?= osmesa

.PHONY: install demo test test-slow format check clean system-deps browser-deps train sweep default-model

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	touch $(STAMP)

install: $(STAMP) system-deps

# Offscreen rendering needs OSMesa (Debian's libosmesa6); installed when missing and we are root.
system-deps: browser-deps
	@if ! ldconfig -p | grep -q libOSMesa; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    (apt-get update -qq && apt-get install -y -qq libosmesa6) >/dev/null 2>&1 || echo "warning: could not install libosmesa6; rendering is disabled"; \
	  else echo "warning: libosmesa6 missing (apt-get install libosmesa6); rendering is disabled"; fi; \
	fi

# The browser test of `mjx-reorient view` (tests/test_view.py) screenshots the page in headless
# Chromium (Debian's chromium): installed with the system deps when missing and we are root.
browser-deps:
	@if ! command -v chromium >/dev/null; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium chromium-driver) >/dev/null 2>&1 || echo "warning: could not install chromium; the browser test is skipped"; \
	  else echo "warning: chromium missing (apt-get install chromium); the browser test is skipped"; fi; \
	fi

demo: install
	$(VENV)/bin/mjx-reorient demo --seed $(SEED) --out $(OUT)

# Training (issues 11, 15): stages I-III on the small preset into runs/$(RUN), exported to runs/$(RUN)/model.
# The default is the shipped model's pipeline at a small scale: solver-domain labels (the segments
# the solver plans) of 24 scenes of training objects, and, for the gate, of 8 scenes of held-out
# objects (other seeds); each made on demand (labels are resumable; minutes on an idle 2-core CPU).
# `make default-model` rebuilds the shipped model (models/default: the scene PCE, a shared [128, 32] trunk) at full scale from nothing (experiments/rebuild_default_model.sh).
LABELS ?= out/labels_small
UNSEEN ?= out/labels_small_unseen
RUN ?= small-$(shell date -u +%Y%m%d-%H%M%S)
STAGES ?= 1 2 3
TRAIN_ARGS ?= --scene-pce.hidden 128 32 --scene-pce.trunk

out/labels_small/train.npz: | $(STAMP)
	$(VENV)/bin/mjx-reorient labels --n 2048 --n-test 256 --seed 0 --scenes 0..23 --objects train --backend cpu --chunk-size 1024 --out out/labels_small --no-progress

out/labels_small_unseen/test.npz: | $(STAMP)
	$(VENV)/bin/mjx-reorient labels --n 0 --n-test 768 --seed 1 --scenes 9500..9507 --objects test --backend cpu --chunk-size 768 --out out/labels_small_unseen --no-progress

out/labels_random/train.npz: | $(STAMP)
	$(VENV)/bin/mjx-reorient labels --queries random --n 2000 --n-test 500 --backend cpu --out out/labels_random --no-progress

train: install $(LABELS)/train.npz $(if $(UNSEEN),$(UNSEEN)/test.npz)
	$(VENV)/bin/mjx-reorient train --preset small --labels-dir $(LABELS) $(if $(UNSEEN),--unseen-dir $(UNSEEN)) --name $(RUN) --stages $(STAGES) $(TRAIN_ARGS)

default-model: install
	experiments/rebuild_default_model.sh

# PCE sweep: widths x losses groups, learning rates x seeds vmapped; table in runs/sweep-*/results.md
SWEEP_ARGS ?= --encoding euler --hidden "100,10;256,64;256,256" --lr 1e-3,3e-3,1e-2 --seeds 0,1 --epochs 150 --loss mse,l1
sweep: install $(LABELS)/train.npz $(if $(UNSEEN),$(UNSEEN)/test.npz)
	$(VENV)/bin/mjx-reorient sweep --labels-dir $(LABELS) $(if $(UNSEEN),--unseen-dir $(UNSEEN)) --out runs/sweep-$(shell date -u +%Y%m%d-%H%M%S) $(SWEEP_ARGS)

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
