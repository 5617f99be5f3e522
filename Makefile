# Two commands do all the set-up: `make demo` and `make test` create .venv on first use and install everything.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-$(shell cat pyproject.toml constraints.txt | cksum | cut -d' ' -f1)
export MUJOCO_GL ?= egl
OUT ?= out

.PHONY: demo test bench model system-deps clean

demo: $(STAMP) system-deps
	$(BIN)/theta-sim demo --out $(OUT)/demo --quiet
	$(BIN)/theta-sim gestures --png $(OUT)/gestures.png
	@echo "the loop: $(OUT)/demo/demo.mp4, $(OUT)/demo/angles.png, $(OUT)/demo/report.json; contact sheet: $(OUT)/gestures.png"

test: $(STAMP) system-deps
	$(BIN)/python -m pytest -q

bench: $(STAMP) system-deps
	$(BIN)/python benchmarks/physics_speed.py
	$(BIN)/python benchmarks/render_speed.py
	$(BIN)/python benchmarks/serial_speed.py
	$(BIN)/python benchmarks/perception_speed.py
	$(BIN)/python benchmarks/segmenter_int8.py
	$(BIN)/python benchmarks/train_speed.py
	$(BIN)/python benchmarks/loop_speed.py

# Regenerate both hands' MJCF (assets/dexhand, assets/operator_hand) from their dimension tables.
model: $(STAMP)
	$(BIN)/theta-sim build-model

system-deps:
	@bash scripts/install-system-deps.sh

$(STAMP): pyproject.toml constraints.txt
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet pip==26.3
	$(BIN)/python -m pip install --quiet -c constraints.txt -e '.[dev]'
	rm -f $(VENV)/.installed-* && touch $@

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache firmware/build
