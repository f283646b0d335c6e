PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test test-fast fuzz bench clean

BENCH_STAMP := $(VENV)/.installed-bench

$(BENCH_STAMP): $(STAMP)
	$(BIN)/pip install -q -e '.[bench]'
	touch $(BENCH_STAMP)

bench: $(BENCH_STAMP)
	$(BIN)/python bench/run.py

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[test,dask]'
	touch $(STAMP)

SEEDS := harmonic_oscillator robot_arm double_spring_mass f8_aircraft f8_aircraft_garrard

run: $(STAMP)
	@for p in $(SEEDS); do echo "toc solve problems/$$p.yaml"; $(BIN)/toc solve problems/$$p.yaml --quiet || exit $$?; done
	$(BIN)/toc compare $(foreach p,$(SEEDS),problems/$(p).yaml)

test: $(STAMP)
	$(BIN)/python -m pytest -q

test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -m "not slow"

fuzz: $(STAMP)
	HYPOTHESIS_PROFILE=fuzz $(BIN)/python -m pytest -q tests/test_parser_property.py

clean:
	rm -rf $(VENV) build *.egg-info
