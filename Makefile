# refit_pipeline developer commands. `make demo` and `make test` work on a fresh clone.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
# the demo needs only the runtime dependencies; tests and benchmarks add the dev extra
RUN_STAMP := $(VENV)/.installed-run

.PHONY: install constraints browser strace lint test test-all demo demo-sequence report report-sequence bench bench-blender assets clean

# every install takes the versions the suite is tested with (constraints.txt, refreshed on
# purpose by `make constraints`), so a fresh machine gets the same numerics as CI
CONSTRAINTS := constraints.txt

$(RUN_STAMP): pyproject.toml $(CONSTRAINTS)
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -c $(CONSTRAINTS) -e .
	touch $(RUN_STAMP)

$(STAMP): pyproject.toml $(CONSTRAINTS) $(RUN_STAMP)
	$(PY) -m pip install -q -c $(CONSTRAINTS) -e '.[dev]'
	touch $(STAMP)

# re-resolve every dependency from pyproject.toml alone, in a scratch venv, and write the
# versions to constraints.txt; then `make test` and commit both
constraints:
	rm -rf .venv-constraints && $(PYTHON) -m venv .venv-constraints
	.venv-constraints/bin/python -m pip install -q --upgrade pip
	.venv-constraints/bin/python -m pip install -q -e '.[dev]'
	{ sed -n '1,2p' $(CONSTRAINTS); .venv-constraints/bin/python -m pip freeze --exclude-editable \
	  | grep -iv '^refit' | grep -v ' @ ' | LC_ALL=C sort -f; } > $(CONSTRAINTS).new
	mv $(CONSTRAINTS).new $(CONSTRAINTS) && rm -rf .venv-constraints

install: $(STAMP)

# headless Chromium for the report tests (Debian's package; needs root or passwordless sudo)
browser:
	@command -v chromium >/dev/null 2>&1 || { \
	  SUDO=""; [ "$$(id -u)" -eq 0 ] || SUDO="sudo -n"; \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq chromium; }
	@chromium --version

# strace for the durable-write test, which watches the fsync calls (Debian's package)
strace:
	@command -v strace >/dev/null 2>&1 || { \
	  SUDO=""; [ "$$(id -u)" -eq 0 ] || SUDO="sudo -n"; \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq strace; }

# ruff, rules in pyproject.toml (about a second, so `make test` runs it first)
lint: $(STAMP)
	$(VENV)/bin/ruff check .

# default suite: fast (under ~10 minutes on 2 cores); slow tests are in test-all
# the report tests need the browser and the durable-write test strace: `make test` installs
# both first (apt; root or passwordless sudo)
test: $(STAMP) browser strace lint
	$(PY) -m pytest -q

test-all: $(STAMP) browser strace lint
	$(PY) -m pytest -q -m ''

demo: $(RUN_STAMP)
	$(VENV)/bin/refit-pipeline run configs/sample.yaml --workers 2
	@echo ""
	@echo "Done. Outputs are in out/sample/:"
	@echo "  out/sample/garments/<garment>.usda   assembly layer: the untouched garment plus a variant"
	@echo "                                       set 'fit' with one variant per character"
	@echo "  out/sample/tasks/<garment>/<target>.usdc   the refit points, one time sample per pose"
	@echo "View: usdview out/sample/garments/tshirt.usda (pick a 'fit' variant; add the character"
	@echo "from sample_assets/characters/ to see it worn), or:"
	@echo "  $(VENV)/bin/refit-pipeline inspect out/sample/garments/tshirt.usda"

# the sample animation (48 frames, sample_assets/sequences) refit frame by frame, bound once
demo-sequence: $(RUN_STAMP)
	$(VENV)/bin/refit-pipeline run configs/sequence.yaml --workers 2
	@echo ""
	@echo "Done. Outputs are in out/sequence/ (one time sample per frame); 'make report-sequence'"
	@echo "plays every frame of every refit in out/sequence_report/index.html."

report-sequence: $(STAMP)
	$(VENV)/bin/refit-pipeline report configs/sequence.yaml -o out/sequence_report --workers 2
	@echo "Open out/sequence_report/index.html in a browser."

# the visual report of the demo's refits (run `make demo` first)
report: $(STAMP)
	$(VENV)/bin/refit-pipeline report configs/sample.yaml -o out/sample_report
	@echo "Open out/sample_report/index.html in a browser."

bench: $(STAMP)
	$(PY) bench/bench_engine.py

# our refit against Blender's Surface Deform (bpy pins numpy < 2, so it gets a venv of its own)
BENCH_VENV ?= .venv-bench
bench-blender:
	test -x $(BENCH_VENV)/bin/python || $(PYTHON) -m venv $(BENCH_VENV)
	$(BENCH_VENV)/bin/python -m pip install -q -e '.[bench,dev]'
	$(BENCH_VENV)/bin/python bench/bench_vs_blender.py --json docs/bench_vs_blender.json \
	  --benchmarks docs/BENCHMARKS.md --plot docs/bench_vs_blender.png

assets: $(STAMP)
	$(PY) sample_assets/generator/build_sample_assets.py

clean:
	rm -rf out .pytest_cache
