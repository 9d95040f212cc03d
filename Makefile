# Set-up and the main jobs; every target creates and uses the local venv.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
BIN    := $(VENV)/bin
DEMO   ?= demo_out

.PHONY: demo test schema schema-check lint bench clean

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e .
	touch $@

$(VENV)/.installed-test: $(VENV)/.installed
	$(PY) -m pip install -q -e ".[test]"
	touch $@

$(VENV)/.installed-bench: $(VENV)/.installed
	$(PY) -m pip install -q -e ".[bench]"
	touch $@

# The README's pictures are the demo's own output, refreshed by every run (deterministic: same bytes).
demo: $(VENV)/.installed
	$(BIN)/usdinteract demo -o $(DEMO)
	mkdir -p docs/images
	cp $(DEMO)/preview/scene/preview.gif docs/images/demo_scene.gif
	cp $(DEMO)/preview/scene/sheet.png docs/images/demo_sheet.png
	cp $(DEMO)/preview/library/library_01.png docs/images/demo_units.png
	cp $(DEMO)/preview/library/patches_01.png docs/images/demo_patches.png

test: $(VENV)/.installed-test
	$(BIN)/ruff check usdinteract tests benchmarks examples
	$(PY) -m pytest -n 2 -q

# Regenerate schemas/generatedSchema.usda and plugInfo.json with usd-core's own usdGenSchema.
schema: $(VENV)/.installed-test
	cd schemas && ../$(PY) -m pxr.Usd.usdGenSchema -q schema.usda .

bench: $(VENV)/.installed-bench
	$(PY) benchmarks/run.py

clean:
	rm -rf $(VENV) $(DEMO) .pytest_cache
