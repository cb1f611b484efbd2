# LastWorkbench: the two commands of the README are `make demo` and `make test`.
# Both install whatever is missing on a fresh Debian 12 machine (as root) first;
# a second run does no install work (every step checks before it acts).

SHELL := /bin/bash
ROOT := $(abspath $(dir $(lastword $(MAKEFILE_LIST))))
VENV := $(ROOT)/.venv
PY := $(VENV)/bin/python
# Debian packages: FreeCAD and the python3 stack for /usr/bin/python3 (FreeCAD's interpreter).
APT_PACKAGES := freecad python3-numpy python3-scipy python3-opencv python3-serial \
	python3-pytest python3-matplotlib python3-hypothesis python3-venv xvfb xauth \
	python3-dask python3-distributed linuxcnc-uspace python3-threadpoolctl python3-pytest-xdist
# FreeCAD's user Mod folder: 0.20/0.21 use the unversioned one; 1.x reads a versioned one.
MOD_DIRS := $(HOME)/.local/share/FreeCAD/Mod
DEMO_OUT := $(ROOT)/build/demo
PYTEST_ARGS ?=
# test workers (pytest-xdist): a file per worker at a time, the GUI files on one
TEST_JOBS ?= 2

.PHONY: setup apt venv install-mod demo test bench clean

setup: apt venv install-mod

apt:
	@missing=$$(for p in $(APT_PACKAGES); do \
		dpkg-query -W -f='$${Status}' $$p 2>/dev/null | grep -q "install ok installed" || echo $$p; done); \
	if [ -n "$$missing" ]; then \
		echo "setup: installing Debian packages:" $$missing; \
		apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q $$missing; \
	fi

# The venv sees Debian's numpy/scipy/FreeCAD python stack; pip-only packages go in it.
venv: $(VENV)/.stamp
$(VENV)/.stamp: requirements-venv.txt | apt
	@[ -x $(PY) ] || /usr/bin/python3 -m venv --system-site-packages $(VENV)
	@if grep -qv '^\s*\(#\|$$\)' requirements-venv.txt; then \
		$(PY) -m pip install -q --disable-pip-version-check -r requirements-venv.txt; fi
	@touch $@

# A symlink of the checkout into FreeCAD's user Mod folder installs the workbench for the
# GUI, freecadcmd and reopened documents (Debian's FreeCAD refuses proxies from elsewhere).
install-mod: | apt
	@cd $(ROOT) && $(PY) -m LastWorkbench.install_mod "$(ROOT)"

demo: setup
	@$(ROOT)/bin/lastwb demo --out "$(DEMO_OUT)"

test: setup
	@cd $(ROOT) && $(PY) -m pytest tests -n $(TEST_JOBS) --dist loadgroup $(PYTEST_ARGS)

bench: setup
	@cd $(ROOT) && $(PY) bench/run.py

clean:
	rm -rf $(ROOT)/build $(ROOT)/.pytest_cache
