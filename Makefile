# Two commands do all the set-up on a fresh machine:
#   make demo   -> creates .venv when missing, runs `hybrid-vo compare --seq 05`
#   make test   -> creates .venv when missing, runs the test suite
PY      ?= python3
VENV    ?= .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
TORCH   ?= torch==2.13.0
PYTEST_ARGS ?= -n 2

.PHONY: venv test test-all demo clean

$(STAMP): pyproject.toml
	@# open3d needs libusb-1.0 to import (Debian package libusb-1.0-0)
	@ldconfig -p | grep -q libusb-1.0 || { \
	  echo "installing Debian libusb-1.0-0 (open3d needs it)"; \
	  (apt-get update -qq && apt-get install -y -qq libusb-1.0-0) >/dev/null || \
	  { echo "could not install libusb-1.0-0; run: apt-get install libusb-1.0-0" >&2; exit 1; }; }
	@test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	@# CPU wheel by default; GPU users: install your own torch into .venv first and set TORCH=
	@if [ -n "$(TORCH)" ] && ! $(BIN)/python -c "import torch" 2>/dev/null; then \
	  $(BIN)/pip install -q "$(TORCH)"; fi
	$(BIN)/pip install -q -e ".[dev]"
	@touch $(STAMP)

venv: $(STAMP)

test: $(STAMP)
	$(BIN)/python -m pytest $(PYTEST_ARGS)

test-all: $(STAMP)
	$(BIN)/python -m pytest $(PYTEST_ARGS) --runslow

demo: $(STAMP)
	$(BIN)/hybrid-vo compare --seq 05 --out out/compare_05

clean:
	rm -rf $(VENV) out
