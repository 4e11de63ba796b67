# fpi-cl: set-up, tests, demo. `make setup` is idempotent: apt only for what is missing,
# the venv in .venv/ (Debian's python3 with system site packages, for numpy, pyopenvdb
# and OpenImageIO), pip for the rest.
SHELL := /bin/bash
VENV := .venv
PY := $(VENV)/bin/python
APT_PACKAGES := pocl-opencl-icd ocl-icd-libopencl1 python3-openvdb python3-openimageio \
                python3-numpy python3-venv python3-scipy
STAMP := $(VENV)/bin/fpi-cl

.PHONY: setup test demo renders bench clean-venv

setup: $(STAMP)

$(STAMP): setup.cfg pyproject.toml constraints.txt
	@missing=""; for p in $(APT_PACKAGES); do \
	  dpkg-query -W -f='$${Status}' $$p 2>/dev/null | grep -q "install ok installed" || missing="$$missing $$p"; \
	done; \
	if [ -n "$$missing" ]; then \
	  echo "installing:$$missing"; \
	  SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq $$missing; \
	fi
	@[ -x $(PY) ] || /usr/bin/python3 -m venv --system-site-packages $(VENV)
	@sed "s/^numpy==.*/numpy==$$(/usr/bin/python3 -c 'import numpy; print(numpy.__version__)')/" \
	  constraints.txt > $(VENV)/constraints.txt
	$(PY) -m pip install -q --disable-pip-version-check -c $(VENV)/constraints.txt -e '.[test,plots]'
	@touch $(STAMP)

test: setup
	$(PY) -m pytest -q

# The default render: a beam through a volume sphere (seconds on a 2-core CPU).
demo: setup
	$(VENV)/bin/fpi-cl render configs/render/demo.yaml --out renders
	@echo "demo images: renders/demo.png (log value), renders/demo.exr (linear value), renders/demo_error.exr, renders/demo.json"

# Every scene of configs/render/ (about 3 minutes on a 2-core CPU); pictures in renders/.
renders: setup
	$(VENV)/bin/fpi-cl render configs/render/*.yaml --out renders

bench: setup
	$(VENV)/bin/fpi-cl bench

clean-venv:
	rm -rf $(VENV)
