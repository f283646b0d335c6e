PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test test-fast fuzz bench bench-scale bench-imports examples clean

BENCH_STAMP := $(VENV)/.installed-bench

# byte-compile toc's modules: an editable install leaves that to the first import, which
# never writes it where PYTHONDONTWRITEBYTECODE is set (then every run compiles toc from
# source, about 0.2 s); a stale .pyc is ignored by Python, so this is safe to repeat
COMPILE = $(BIN)/python -m compileall -q toc_cli

$(BENCH_STAMP): $(STAMP)
	$(BIN)/pip install -q -e '.[bench]'
	touch $(BENCH_STAMP)

bench: $(BENCH_STAMP)
	$(COMPILE)
	$(BIN)/python bench/run.py

# second solve cold/warm cache, chains of 12-40 integrators, the README sweep cold/warm
bench-scale: $(STAMP)
	$(COMPILE)
	$(BIN)/python bench/scale.py

bench-imports: $(STAMP)
	$(COMPILE)
	$(BIN)/python bench/imports.py

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[test,dask]'
	$(COMPILE)
	touch $(STAMP)

SEEDS := harmonic_oscillator robot_arm double_spring_mass f8_aircraft f8_aircraft_garrard

# run and bench write under results/ (ignored by git); `make examples` copies their tables
# to the committed docs/examples/ that the README shows (a maintainer's step, on purpose)
run: $(STAMP)
	@$(COMPILE)
	@for p in $(SEEDS); do echo "toc solve problems/$$p.yaml"; $(BIN)/toc solve problems/$$p.yaml --quiet || exit $$?; done
	$(BIN)/toc compare $(foreach p,$(SEEDS),problems/$(p).yaml)

examples:
	@test -f results/compare.md || { echo "no results/compare.md: run make run first"; exit 1; }
	cp results/compare.md results/compare.json docs/examples/
	@if [ -f results/bench.md ]; then cp results/bench.md results/bench.json docs/examples/; \
	else echo "no results/bench.md (make bench): docs/examples/bench.* kept"; fi

test: $(STAMP)
	$(BIN)/python -m pytest -q

test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -m "not slow" -n 2

fuzz: $(STAMP)
	HYPOTHESIS_PROFILE=fuzz $(BIN)/python -m pytest -q tests/test_parser_property.py

clean:
	rm -rf $(VENV) build *.egg-info
