# fpi-cl: set-up, tests, demo. `make setup` is idempotent: apt only for what is missing,
# the venv in .venv/ (Debian's python3 with system site packages, for numpy, pyopenvdb
# and OpenImageIO), pip for the rest.
SHELL := /bin/bash
VENV := .venv
PY := $(VENV)/bin/python
APT_PACKAGES := pocl-opencl-icd ocl-icd-libopencl1 python3-openvdb python3-openimageio \
                python3-numpy python3-venv python3-scipy
STAMP := $(VENV)/bin/fpi-cl

.PHONY: setup test test-all wheel-check demo renders bench clean-venv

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
	$(PY) -m pip install -q --disable-pip-version-check -c $(VENV)/constraints.txt -e '.[test,plots,dask,mcx,xarray,progress]'
	@touch $(STAMP)

# Tests run in one worker process per CPU (pytest-xdist): kernel builds and host work are
# single-threaded, so two workers on two cores halve the wall time.
test: setup
	$(PY) -m pytest -q -n auto -m "not study"

# Everything, the verification studies included (about two minutes more).
test-all: setup
	$(PY) -m pytest -q -n auto

# The package as a user installs it: a wheel (not editable) in a fresh venv with system
# site packages, `fpi-cl solve` and `fpi-cl render` run from an empty folder, so the kernels
# must come from the installed package. The wheel is built from a copy of the files git
# knows (tracked, or untracked and not ignored), so a stale build/ cannot leak into it.
wheel-check: setup
	@set -euo pipefail; \
	repo=$$(pwd); tmp=$$(mktemp -d); trap 'rm -rf "$$tmp"' EXIT; \
	mkdir -p "$$tmp/src" "$$tmp/wheels" "$$tmp/run"; \
	src="$$repo"; \
	if git rev-parse --is-inside-work-tree >/dev/null 2>&1; then \
	  src="$$tmp/src"; \
	  git ls-files -z -co --exclude-standard | while IFS= read -r -d '' f; do \
	    if [ -f "$$f" ]; then cp --parents "$$f" "$$src"; fi; done; \
	fi; \
	echo "wheel-check: building the wheel"; \
	$(PY) -m pip wheel -q --disable-pip-version-check --no-deps --no-build-isolation \
	  -w "$$tmp/wheels" "$$src" >"$$tmp/build.log" 2>&1 || { cat "$$tmp/build.log"; exit 1; }; \
	wheel=$$(ls "$$tmp"/wheels/fpi_cl-*.whl); \
	/usr/bin/python3 -c 'import sys, zipfile; names = zipfile.ZipFile(sys.argv[1]).namelist(); \
	  sys.exit(0 if "fpi_cl/device/kernels/generate.cl" in names else sys.argv[1] + " has no kernels")' "$$wheel"; \
	echo "wheel-check: installing $$(basename $$wheel) into a fresh venv"; \
	/usr/bin/python3 -m venv --system-site-packages "$$tmp/venv"; \
	"$$tmp/venv/bin/python" -m pip install -q --disable-pip-version-check \
	  -c "$$repo/$(VENV)/constraints.txt" "$$wheel"; \
	cd "$$tmp/run"; \
	unset FPI_CL_KERNELS; \
	where=$$("$$tmp/venv/bin/python" -c 'import fpi_cl; print(fpi_cl.__file__)'); \
	case "$$where" in "$$tmp/venv/"*) ;; *) echo "wheel-check: fpi_cl imported from $$where"; exit 1;; esac; \
	echo "wheel-check: fpi-cl solve"; \
	"$$tmp/venv/bin/fpi-cl" solve "$$repo/configs/solve/single.yaml" --paths 20000 --format json > solve.json; \
	"$$tmp/venv/bin/python" -c 'import json, sys; r = json.load(open("solve.json")); \
	  sys.exit(0 if r and float(r[0]["value"]) > 0 else "wheel-check: solve gave no value")'; \
	echo "wheel-check: fpi-cl render"; \
	"$$tmp/venv/bin/fpi-cl" render "$$repo/configs/render/demo.yaml" --paths-per-pixel 64 --out "$$tmp/run/renders"; \
	for f in demo.png demo.exr demo_error.exr demo.json; do \
	  [ -s "renders/$$f" ] || { echo "wheel-check: render wrote no $$f"; exit 1; }; done; \
	echo "wheel-check: passed (the wheel's fpi-cl solves and renders from an empty folder)"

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
