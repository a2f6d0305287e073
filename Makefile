# vibrotex: every target bootstraps .venv on first use.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp

.PHONY: demo demo-results observer-calibration test lint typecheck bench bench-quick docs clean

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev,docs,metrics]'
	@touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/vibrotex demo

# the demo's figures in the documentation come from this run (tests/test_demo.py checks it)
demo-results: $(STAMP)
	$(VENV)/bin/vibrotex demo --out out/demo --results-json docs/demo-results.json

# the observer's calibration and sensitivity in the documentation (tests/test_calibration.py)
observer-calibration: $(STAMP)
	$(PY) -m experiment.session.calibration --out docs/observer-calibration.json

test: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .
	$(PY) -m mypy
	$(PY) -m pytest -q -n 2 --dist loadfile --no-loadscope-reorder
	NO_MKDOCS_2_WARNING=1 $(PY) -m mkdocs build --strict --quiet --site-dir $(VENV)/site

lint: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .

typecheck: $(STAMP)
	$(PY) -m mypy

bench: $(STAMP)
	$(PY) benchmarks/run_all.py --save docs/benchmarks

bench-quick: $(STAMP)
	$(PY) benchmarks/run_all.py --quick

docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(PY) -m mkdocs build --strict --site-dir site

clean:
	rm -rf $(VENV) .pytest_cache .hypothesis build *.egg-info site

# --- firmware (issue 15): the device firmware's host build, firmware/build/vibrotex-device.
# Needs only a C compiler; see firmware/README.md (board builds use the vendor toolchain).
.PHONY: firmware
firmware:
	$(MAKE) -C firmware
