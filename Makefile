# Set-up and the main jobs; every target creates and uses the local venv.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
BIN    := $(VENV)/bin
DEMO   ?= demo_out
# Blender's bpy pins numpy<2: it gets its own venv, which the Blender round-trip tests run in a subprocess.
BLENDER_VENV ?= .venv-blender

.PHONY: demo test schema schema-check lint bench clean

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e .
	touch $@

$(VENV)/.installed-test: $(VENV)/.installed
	$(PY) -m pip install -q -e ".[test]"
	touch $@

# The `blender` extra of pyproject.toml (bpy for Python 3.11). Without it (another Python, no network) the
# Blender tests skip and say why.
$(BLENDER_VENV)/.installed: pyproject.toml $(VENV)/.installed
	$(PYTHON) -m venv $(BLENDER_VENV)
	$(PY) -c 'import tomllib; print("\n".join(tomllib.load(open("pyproject.toml", "rb"))["project"]["optional-dependencies"]["blender"]))' > $(BLENDER_VENV)/requirements.txt
	$(BLENDER_VENV)/bin/python -m pip install -q -r $(BLENDER_VENV)/requirements.txt \
		|| echo "bpy not installed into $(BLENDER_VENV): the Blender round-trip tests will skip"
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

# A fight crowd from the real Bandai Namco mocap (CC BY-NC, read from ../shared/mocap, never copied):
# library with graph completion, the fight patterns, connectivity, 20 characters x 30 s, check.
BANDAI_DEMO ?= demo_bandai
BANDAI_MOCAP ?= ../shared/mocap/bandai-namco-research-motiondataset-1
.PHONY: demo-bandai
demo-bandai: $(VENV)/.installed
	@test -d $(BANDAI_MOCAP) || { echo "no Bandai mocap at $(BANDAI_MOCAP)"; exit 1; }
	$(BIN)/usdinteract library build --annotations examples/bandai/annotations.toml -o $(BANDAI_DEMO)/LIB.usda
	$(BIN)/usdinteract patches build $(BANDAI_DEMO)/LIB.usda --patterns examples/bandai/fight.toml
	$(BIN)/usdinteract connect $(BANDAI_DEMO)/LIB.usda
	$(BIN)/usdinteract compose $(BANDAI_DEMO)/LIB.usda --characters 20 --seconds 30 --arena 8,8 \
		-o $(BANDAI_DEMO)/scene/SCENE.usda
	$(BIN)/usdinteract info $(BANDAI_DEMO)/scene/SCENE.usda
	$(BIN)/usdinteract check $(BANDAI_DEMO)/scene/SCENE.usda

test: $(VENV)/.installed-test $(BLENDER_VENV)/.installed
	$(BIN)/ruff check usdinteract tests benchmarks examples
	$(PY) -m pytest -n 2 -q

# Regenerate schemas/generatedSchema.usda and plugInfo.json with usd-core's own usdGenSchema.
schema: $(VENV)/.installed-test
	cd schemas && ../$(PY) -m pxr.Usd.usdGenSchema -q schema.usda .

bench: $(VENV)/.installed-bench $(BLENDER_VENV)/.installed
	$(PY) benchmarks/run.py

clean:
	rm -rf $(VENV) $(BLENDER_VENV) $(DEMO) .pytest_cache
