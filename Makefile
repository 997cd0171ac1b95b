# The two entry points of the README: `make demo` (set up + run the main job) and `make test`.
PY ?= $(shell test -x /usr/bin/python3 && echo /usr/bin/python3 || echo python3)
VENV := .venv
BIN := $(VENV)/bin
OUT ?= out

.PHONY: demo test lint setup clean bench fuzz

$(BIN)/roboloc: pyproject.toml
	$(PY) -m venv --system-site-packages $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(BIN)/roboloc

setup: $(BIN)/roboloc

demo: setup
	$(BIN)/roboloc demo --scenario all --out $(OUT)/demo

lint: setup
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/ruff format --check src tests benchmarks
	$(BIN)/mypy

test: setup lint
	$(BIN)/python -m pytest --cov=roboloc --cov-report=term

# The config fuzz tests with 10,000 examples each instead of make test's 200 (a few minutes per
# test); FUZZ_SEED picks the examples, so a run can be repeated.
FUZZ_SEED ?= 13
fuzz: setup
	ROBOLOC_HYPOTHESIS_PROFILE=fuzz $(BIN)/python -m pytest tests/config/test_fuzz.py -q \
		-p no:cacheprovider --hypothesis-seed=$(FUZZ_SEED) --hypothesis-show-statistics

bench: setup
	$(BIN)/python benchmarks/bench_core.py

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache .mypy_cache .ruff_cache
