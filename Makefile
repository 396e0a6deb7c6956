# Two commands for a new user: `make demo` and `make test`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup gl-libs test demo bench device-wheels clean

setup: $(STAMP) gl-libs

# System OpenGL for headless rendering (`maaip render`, the demo's video): EGL, and OSMesa as
# the software fallback. Installed from Debian/Ubuntu packages when missing and we are root;
# otherwise a note (nothing else needs them).
GL_PACKAGES := libegl1 libgl1-mesa-dri libosmesa6
gl-libs:
	@if ldconfig -p | grep -q libEGL.so && ldconfig -p | grep -q libOSMesa; then :; \
	elif command -v apt-get >/dev/null && [ "$$(id -u)" = 0 ]; then \
	  echo "installing $(GL_PACKAGES) (headless OpenGL for maaip render)"; \
	  DEBIAN_FRONTEND=noninteractive timeout 600 apt-get install -y -q $(GL_PACKAGES) >/dev/null 2>&1 \
	  || (timeout 300 apt-get update -q >/dev/null 2>&1 && DEBIAN_FRONTEND=noninteractive timeout 600 apt-get install -y -q $(GL_PACKAGES) >/dev/null 2>&1) \
	  || echo "warning: could not install $(GL_PACKAGES); maaip render needs EGL or OSMesa"; \
	else echo "note: maaip render needs $(GL_PACKAGES) (sudo apt-get install $(GL_PACKAGES))"; fi

# torch first, pinned to the CPU build that lies on this disk, so pip never pulls a CUDA build.
$(STAMP): pyproject.toml
	test -d $(VENV) || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet torch==2.13.0
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $(STAMP)

test: setup
	$(BIN)/python -m pytest -q

# The whole pipeline on the bundled sample (raw_mocap/, made by `maaip synth`); outputs in demo/,
# rewritten on every run. 2-4 minutes on 2 cores (setup not counted; measured 1 m 46 s on a quiet machine).
DEMO := demo
DEMO_ITERATIONS ?= 120
demo: setup
	rm -rf $(DEMO)/run
	$(BIN)/maaip ingest raw_mocap -o $(DEMO)/takes.h5
	$(BIN)/maaip retarget $(DEMO)/takes.h5 --single $(DEMO)/ds.h5 --interaction $(DEMO)/duo.h5 --also-single
	$(BIN)/maaip train --single $(DEMO)/ds.h5 --interaction $(DEMO)/duo.h5 --preset cpu --out $(DEMO)/run \
		--iterations $(DEMO_ITERATIONS)
	$(BIN)/maaip report damage $(DEMO)/run --episodes 8 --length 300 --out $(DEMO)/reports
	$(BIN)/maaip render $(DEMO)/run -o $(DEMO)/bout.mp4 --frames 300
	$(BIN)/maaip report curves $(DEMO)/run -o $(DEMO)/curves.png
	@echo "demo outputs: $(DEMO)/takes.h5 $(DEMO)/ds.h5 $(DEMO)/duo.h5 $(DEMO)/run/ $(DEMO)/reports/damage.md $(DEMO)/bout.mp4 $(DEMO)/curves.png"

bench: setup
	$(BIN)/python bench/sim.py
	$(BIN)/python bench/ingest.py
	$(BIN)/python bench/retarget.py
	$(BIN)/python bench/retarget_bvh.py
	$(BIN)/python bench/retarget_offsets.py
	$(BIN)/python bench/train.py

# Python 3.12 wheels, at this venv's versions, of what a bare PyTorch-with-CUDA image lacks, for
# bench/device_check.sh on a GPU machine that has no network (it installs them from .whl/).
DEVICE_WHEELS := mujoco mujoco-core mujoco-studio glfw pyopengl c3d ezc3d
device-wheels: setup
	rm -rf .whl && mkdir -p .whl
	for p in $(DEVICE_WHEELS); do \
	  v=$$($(BIN)/python -c "import importlib.metadata as m; print(m.version('$$p'))") || exit 1; \
	  $(BIN)/pip download --quiet --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
	    --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 --platform manylinux_2_17_x86_64 \
	    --platform manylinux2014_x86_64 -d .whl "$$p==$$v" || exit 1; \
	done
	@ls .whl

clean:
	rm -rf $(VENV) build *.egg-info
