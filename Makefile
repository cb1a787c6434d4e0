# refit_pipeline developer commands. `make demo` and `make test` work on a fresh clone.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: install test test-all demo bench assets clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	touch $(STAMP)

install: $(STAMP)

# default suite: fast (under ~10 minutes on 2 cores); slow tests are in test-all
test: $(STAMP)
	$(PY) -m pytest -q

test-all: $(STAMP)
	$(PY) -m pytest -q -m ''

demo: $(STAMP)
	$(VENV)/bin/refit-pipeline run configs/sample.yaml
	@echo ""
	@echo "Refit garments written under out/sample/ (one assembly .usda per garment with a"
	@echo "variant set 'fit': one variant per character)."
	@echo "View: usdview out/sample/<garment>.usda, then pick a variant in the 'fit' variant set,"
	@echo "or: $(VENV)/bin/refit-pipeline inspect out/sample/<garment>.usda"

bench: $(STAMP)
	$(PY) bench/bench_engine.py

assets: $(STAMP)
	$(PY) sample_assets/generator/build_sample_assets.py

clean:
	rm -rf out .pytest_cache
