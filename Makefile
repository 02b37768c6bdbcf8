# Two commands do all the set-up on a fresh machine (Python 3 with venv):
#   make demo   creates .venv, installs stereoloc, runs the end-to-end demo on embedded data
#   make test   same set-up plus the test extras, runs the test suite
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
DEMO_OUT ?= demo-out

.PHONY: demo test bench sysdeps venv install install-test clean

# open3d's wheel links against libusb-1.0; install it when we are root and it is missing.
sysdeps:
	@if ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then :; \
	elif [ "$$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then \
	  echo "installing libusb-1.0-0 (needed by open3d)"; \
	  (apt-get install -y -q libusb-1.0-0 >/dev/null 2>&1 || \
	   (apt-get update -q >/dev/null 2>&1 && apt-get install -y -q libusb-1.0-0 >/dev/null)) || \
	  echo "warning: could not install libusb-1.0-0; open3d features will be unavailable"; \
	else \
	  echo "note: libusb-1.0 is missing; open3d needs it. Install it with: sudo apt-get install libusb-1.0-0"; \
	fi

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip

$(VENV)/.installed: $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install -q -e .
	@touch $@

$(VENV)/.installed-test: $(VENV)/.installed
	$(BIN)/python -m pip install -q -e '.[test]'
	@touch $@

venv: $(BIN)/python
install: sysdeps $(VENV)/.installed
install-test: sysdeps $(VENV)/.installed-test

demo: install
	$(BIN)/stereoloc demo -o $(DEMO_OUT)

test: install-test
	$(BIN)/python -m pytest -q -n 2 --timeout=900 tests

bench: install-test
	$(BIN)/python benchmarks/run.py

clean:
	rm -rf $(VENV) $(DEMO_OUT) build *.egg-info
