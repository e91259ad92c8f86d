# The two commands a newcomer runs:  make demo   |   make test
# Both create .venv/ (Python 3.11) with the pinned environment on first use and reuse it after.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test test-py313 venv clean-venv free-body addon

$(STAMP): requirements.lock pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade "pip>=24" "setuptools>=77"
	$(PY) -m pip install -q -r requirements.lock
	$(PY) -m pip install -q --no-deps --no-build-isolation -e .
	@touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(PY) -m idol_core.cli demo -o out/demo
	$(PY) -m idol_blender.runner build-scene --avatar out/demo/avatar.npz --name demo \
	  --motion examples/motion/cmu_01_01.bvh --fps 30 -o out/demo/scene.blend

test: $(STAMP)
	$(PY) -m pytest tests
	$(PY) -m pytest addon_tests

# The same two suites on Python 3.13 / numpy 2 / bpy 5.2.3 (Blender 5.2 LTS), in a Debian trixie
# chroot outside the checkout (root; made on first use, ~2-3 min; scripts/py313_env.sh).
test-py313:
	scripts/py313_env.sh test

# Rebuild the embedded free body from the anny package (needs anny==0.6.2, ~3 min, large cache).
free-body: $(STAMP)
	$(PY) -m pip install -q "anny==0.6.2"
	ANNY_CACHE_DIR=$${ANNY_CACHE_DIR:-$(HOME)/.cache/anny} $(PY) scripts/build_free_body.py

addon: $(STAMP)
	$(PY) build_addon.py

clean-venv:
	rm -rf $(VENV)
