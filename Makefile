# Quick start: `make demo` (the simulated REBOOT pipeline) and `make test` (the test suite).
# Both create .venv in the repo root when missing and install the toolkit and its plugins into it.
SHELL := /bin/bash
VENV := .venv
VPY := $(VENV)/bin/python
STAMP := $(VENV)/.reboot-installed
PLUGINS := policies/lerobot_policy_rlpd policies/lerobot_policy_vice policies/lerobot_policy_resetbc \
           plugins/lerobot_robot_reboot_hand plugins/lerobot_teleoperator_spacemouse
PROJECT_FILES := pyproject.toml $(addsuffix /pyproject.toml,$(PLUGINS))

# LeRobot 0.6.1 needs Python 3.12: take python3.12 from PATH, then pyenv's own versions.
PYTHON312 := $(shell for p in python3.12 $$HOME/.pyenv/versions/3.12*/bin/python3.12 /usr/local/bin/python3.12 /usr/bin/python3.12; do \
	  c=$$(command -v $$p 2>/dev/null) || continue; \
	  $$c -c 'import sys; sys.exit(0 if sys.version_info[:2] == (3, 12) else 1)' 2>/dev/null && { echo $$c; break; }; done)

export HF_HUB_OFFLINE ?= 1
export MUJOCO_GL ?= egl
export LP_NUM_THREADS ?= 0
export WANDB_MODE ?= disabled
export TOKENIZERS_PARALLELISM ?= false

.PHONY: demo test install lint bench clean-venv gl

$(STAMP): $(PROJECT_FILES)
	@if [ ! -x $(VPY) ]; then \
	  if [ -z "$(PYTHON312)" ]; then \
	    echo "error: Python 3.12 not found (LeRobot 0.6.1 needs it)."; \
	    echo "  install it, e.g. 'pyenv install 3.12' or 'apt-get install python3.12 python3.12-venv', then re-run make."; \
	    exit 1; fi; \
	  echo "creating $(VENV) with $(PYTHON312)"; $(PYTHON312) -m venv $(VENV); fi
	$(VPY) -m pip install -q --upgrade pip
	$(VPY) -m pip install -q -e ".[test,hardware,experiments]" $(addprefix -e ,$(PLUGINS))
	@touch $(STAMP)

# Headless MuJoCo rendering needs Mesa's EGL (see docs/simulator.md); install it when missing and we are root.
gl:
	@if ! ldconfig -p | grep -q libEGL_mesa; then \
	  if [ "$$(id -u)" = 0 ]; then apt-get update -qq && apt-get install -y -qq libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0; \
	  else echo "warning: Mesa EGL missing; run: sudo apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0"; fi; fi

install: $(STAMP) gl

demo: install
	$(VENV)/bin/reboot-demo

test: install
	$(VPY) -m pytest -q

lint: install
	$(VENV)/bin/ruff check .
	$(VPY) scripts/check_layers.py

bench: install
	$(VPY) scripts/bench_sim.py
	$(VPY) scripts/bench_data.py
	$(VPY) scripts/bench_vice.py
	$(VPY) scripts/bench_rlpd.py
	$(VPY) scripts/bench_inductor_threads.py
	$(VPY) scripts/bench_harness.py

clean-venv:
	rm -rf $(VENV)
