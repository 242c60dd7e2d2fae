# slicetrack: `make run` opens the demo, `make test` runs every test. Both set up a fresh machine:
# the Debian packages the app and its tests need, then .venv with the package and its extras.

PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

# Qt's xcb platform, Xvfb for the embedded 3D view's tests, OpenGL for VTK.
DEB_PACKAGES := xvfb xauth libxcb-icccm4 libxcb-keysyms1 libxcb-image0 libxcb-render-util0 \
	libxcb-xinerama0 libxcb-xkb1 libxkbcommon-x11-0 libxcb-cursor0 libxcb-randr0 libxcb-shape0 \
	libxcb-xfixes0 libgl1 libegl1 libfontconfig1 libglib2.0-0 libdbus-1-3 libxrender1

.PHONY: run test demo bench model deps system-deps venv clean

run: deps
	$(BIN)/slicetrack demo -q
	$(BIN)/slicetrack review demo-output --truth demo-output/truth.json

demo: run

test: deps
	QT_QPA_PLATFORM=offscreen $(BIN)/python -m pytest -n 2 --dist loadfile -q -m "not xvfb"
	xvfb-run -a -s "-screen 0 1600x1000x24" env QT_QPA_PLATFORM=xcb $(BIN)/python -m pytest -q -m xvfb tests/xvfb
	$(BIN)/lint-imports

bench: deps
	$(BIN)/python benchmarks/bench_slicing.py

# Reproduces the shipped detector (src/slicetrack/models/default) from seeds; about 20 minutes.
model: deps
	$(BIN)/python scripts/train_default_model.py

deps: system-deps venv

# Installs only what is missing; needs root (or sudo) the first time on a new machine.
system-deps:
	@missing=""; for p in $(DEB_PACKAGES); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
		echo "installing Debian packages:$$missing"; \
		if [ "$$(id -u)" = 0 ]; then SUDO=""; else SUDO="sudo"; fi; \
		$$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq $$missing >/dev/null; \
	fi

venv: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[app,test]'
	touch $(STAMP)

clean:
	rm -rf $(VENV) build dist src/*.egg-info .pytest_cache demo-output
