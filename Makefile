# One-command setup: every target creates the venv and installs what it needs on first use.
PYTHON ?= python3.11
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
MSGS   := $(VENV)/.msgs-built
# torch 2.13.0: on our dev machines a CPU build of it lies on disk. Users may preinstall any
# torch>=2.3 (CUDA builds included); an importable torch is kept as it is.
TORCH_SPEC ?= torch==2.13.0
PIP_QUIET  := -q --disable-pip-version-check
# Tests and benchmarks: every body is type-checked (pyproject's check_untyped_defs), but pytest's
# fixtures and parametrized arguments need no annotations.
MYPY_TESTS := --allow-untyped-defs --allow-incomplete-defs

.PHONY: setup msgs weights lint test demo bench clean
setup: $(STAMP) $(MSGS)

$(STAMP): requirements.txt setup.py
	@test -x $(PY) || $(PYTHON) -m venv $(VENV) || python3 -m venv $(VENV)
	@$(PY) -c "import torch" 2>/dev/null || $(PY) -m pip install $(PIP_QUIET) "$(TORCH_SPEC)" 2>&1 | grep -v "is ignored: it is neither" || true
	@$(PY) -m pip install $(PIP_QUIET) -r requirements.txt 2>&1 | grep -v "is ignored: it is neither" || true
	@$(PY) -m pip install $(PIP_QUIET) --no-deps -e . 2>&1 | grep -v "is ignored: it is neither" || true
	@$(PY) -c "import torch, cv2, rclpy, rosbags, mcap, scipy, yaml, tqdm, light3dpose_ros" \
		|| (echo "environment setup failed (see pip output above)"; exit 1)
	@touch $(STAMP)

# light3dpose_msgs (msg_defs/) built with colcon into the venv; never fails setup (see the script)
$(MSGS): $(STAMP) requirements-msgs.txt $(wildcard msg_defs/*)
	@sh msg_defs/build_into_venv.sh $(VENV)
	@touch $(MSGS)

msgs: $(STAMP)
	@sh msg_defs/build_into_venv.sh $(VENV)
	@touch $(MSGS)

weights: setup
	@$(VENV)/bin/light3dpose setup-weights

# ruff's rules and layout (pyproject.toml) and mypy over the package, tests and benches.
lint: $(STAMP)
	$(VENV)/bin/ruff check
	$(VENV)/bin/ruff format --check
	$(PY) -m mypy
	$(PY) -m mypy $(MYPY_TESTS) test bench

test: weights
	$(PY) -m pytest -q test

demo: weights
	$(VENV)/bin/light3dpose replay sample/panoptic_demo -o out/demo.mcap --png out/demo.png --no-track

# every benchmark in bench/, one after the other (`light3dpose bench NAME ...` runs some)
bench: weights
	$(VENV)/bin/light3dpose bench

clean:
	rm -rf $(VENV) build install log out
