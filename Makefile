# One-command set-up: `make test` and `make demo` create .venv (Python 3.12), install, then run.
SHELL := /bin/bash
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
export MUJOCO_GL ?= egl
export HF_HUB_OFFLINE ?= 1
export TOKENIZERS_PARALLELISM ?= false
# pytest-xdist workers of `make test` (one test file per worker at a time; each may use up to ~2 GB).
TEST_WORKERS ?= 2

# Python 3.12: `python3.12` on PATH, else pyenv's 3.12.x, else a clear error.
PYTHON312 := $(shell command -v python3.12 >/dev/null 2>&1 && PYENV_VERSION=$$(pyenv versions --bare 2>/dev/null | grep -E '^3\.12' | tail -n1) python3.12 -c 'import sys; assert sys.version_info[:2]==(3,12); print(sys.executable)' 2>/dev/null || (ls -d $$(pyenv root 2>/dev/null)/versions/3.12*/bin/python3.12 2>/dev/null | tail -n1))

.PHONY: venv system-packages test demo demo-pipeline lint bench contract-test clean-venv

$(STAMP): pyproject.toml
	@if [ -z "$(PYTHON312)" ]; then \
	  echo "error: Python 3.12 is required (LeRobot 0.7 needs >=3.12) but none was found."; \
	  echo "       Looked for python3.12 on PATH and under \$$(pyenv root)/versions/3.12*."; \
	  echo "       Install it (e.g. 'pyenv install 3.12' or your package manager) and re-run."; exit 1; fi
	@echo "Using $(PYTHON312)"
	@[ -x $(PY) ] || $(PYTHON312) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e ".[dev]"
	@touch $(STAMP)

venv: $(STAMP)

# EGL/OSMesa and FFmpeg (torchcodec's libraries): installed when missing and run as root on Debian/Ubuntu, else
# named in one line (.ci/system-packages).
system-packages:
	@bash .ci/system-packages

test: system-packages $(STAMP)
	$(VENV)/bin/ruff check lerobot_lpaf tests examples lerobot_policy_lpaf.py
	$(VENV)/bin/pytest -q -n $(TEST_WORKERS) --dist loadfile tests

demo: system-packages $(STAMP)
	bash examples/demo.sh

demo-pipeline: system-packages $(STAMP)
	bash examples/demo_pipeline.sh

# LeRobot's own generic policy tests with lpaf added (not in CI: needs a huggingface/lerobot checkout, cloned at the
# installed version's tag unless LEROBOT_SRC points at one).
LEROBOT_SRC ?= .lerobot-src
contract-test: $(STAMP)
	$(PY) tests/contract/run_lerobot_contract.py --lerobot-src $(LEROBOT_SRC)

lint: $(STAMP)
	$(VENV)/bin/ruff check lerobot_lpaf tests examples lerobot_policy_lpaf.py
	$(VENV)/bin/ruff format --check lerobot_lpaf tests examples lerobot_policy_lpaf.py

clean-venv:
	rm -rf $(VENV)
