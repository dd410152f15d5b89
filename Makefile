# lavaman-rl: `make demo` runs the main job on the embedded default, `make test` runs the test suite.
# Both create .venv and install into it first (idempotent: a stamp file skips reinstalling).
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.lavaman-installed
export HF_HUB_OFFLINE := 1
export TRANSFORMERS_OFFLINE := 1
export MUJOCO_GL ?= egl
export MS_SKIP_ASSET_DOWNLOAD_PROMPT := 1

.PHONY: setup demo test test-slow bench screenshots screenshots-docs clean

setup: $(STAMP)

$(STAMP): pyproject.toml scripts/setup_system.sh
	bash scripts/setup_system.sh
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade "pip>=24"
	# torch first and pinned: 2.13.0 is the CPU wheel here, an unpinned torch pulls a CUDA build
	$(BIN)/python -m pip install -q torch==2.13.0
	$(BIN)/python -m pip install -q -e ".[all]"
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/python recipes/main_job.py

test: $(STAMP)
	$(BIN)/python -m pytest -q -x --timeout=900

test-slow: $(STAMP)
	$(BIN)/python -m pytest -q -m slow --timeout=3600

bench: $(STAMP)
	@for f in benchmarks/*.py; do echo "== $$f"; $(BIN)/python $$f || exit 1; done

# `make screenshots` (opt-in, not part of `make test`; needs Chromium: sudo apt-get install -y chromium):
# PNGs of the Rerun recordings that `make demo` (DEMO_OUT) and recipes/bc_franka_kitchen.py (KITCHEN_OUT)
# left, rendered by Rerun's web viewer in headless Chromium, into SHOT_DIR/rerun_<run>_<file>.png.
# `make screenshots-docs` remakes docs/img/rerun_tabletop.png and rerun_pretext.png from two small
# recordings (scripts/example_recordings.py, written under EXAMPLE_RRD).
DEMO_OUT ?= runs/main_job
KITCHEN_OUT ?= runs/bc_franka_kitchen
EXAMPLE_RRD ?= /tmp/lavaman_example_rrd
SHOT_DIR ?= docs/img
SHOT_FLAGS ?= --width 1280 --height 800 --panels collapsed --timeout 1800

screenshots: $(STAMP)
	@n=0; for f in $(DEMO_OUT)/rollouts_*.rrd $(DEMO_OUT)/pretrain/pretrain.rrd $(DEMO_OUT)/pretrain/pretext/pretext.rrd \
	        $(KITCHEN_OUT)/rollouts.rrd; do \
	    [ -f "$$f" ] || continue; n=$$((n + 1)); \
	    case "$$f" in $(KITCHEN_OUT)/*) run=kitchen;; *) run=main_job;; esac; \
	    echo "== $$f"; $(BIN)/python scripts/screenshot_rrd.py "$$f" $(SHOT_DIR)/rerun_$${run}_$$(basename "$$f" .rrd).png $(SHOT_FLAGS) || exit 1; \
	done; \
	[ $$n -gt 0 ] || { echo "no recordings under $(DEMO_OUT) or $(KITCHEN_OUT): run make demo first" >&2; exit 1; }

screenshots-docs: $(STAMP)
	$(BIN)/python scripts/example_recordings.py $(EXAMPLE_RRD)
	$(BIN)/python scripts/screenshot_rrd.py $(EXAMPLE_RRD)/eval.rrd docs/img/rerun_tabletop.png $(SHOT_FLAGS)
	$(BIN)/python scripts/screenshot_rrd.py $(EXAMPLE_RRD)/pretext/pretext.rrd docs/img/rerun_pretext.png $(SHOT_FLAGS)

clean:
	rm -rf $(VENV) build dist *.egg-info
