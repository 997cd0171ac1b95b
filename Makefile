# The two entry points of the README: `make demo` (set up + run the main job) and `make test`.
PY ?= $(shell test -x /usr/bin/python3 && echo /usr/bin/python3 || echo python3)
VENV := .venv
BIN := $(VENV)/bin
OUT ?= out

.PHONY: demo test coverage lint setup setup-ros2 clean bench fuzz soak

$(BIN)/roboloc: pyproject.toml
	$(PY) -m venv --system-site-packages $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test,view,fleet]'
	touch $(BIN)/roboloc

# The live ROS 2 node's tests run their processes in a virtualenv of its own: Jazzy's rclpy
# wheels (the ros2 extra) and Debian's ROS 1 packages, which the main one sees, both provide
# nav_msgs, std_msgs, ... (docs/ros2.md).  make test builds it; the tests find it by its path.
# tf2_msgs, geographic_msgs and robot_localization's services have no wheel: build_interfaces
# generates and compiles them with the wheels' rosidl generators (needs cc and c++).
ROS2_VENV := .venv-ros2
$(ROS2_VENV)/bin/roboloc: pyproject.toml
	$(PY) -m venv $(ROS2_VENV)
	$(ROS2_VENV)/bin/python -m pip install --quiet --upgrade pip
	$(ROS2_VENV)/bin/python -m pip install --quiet -e '.[ros2,view]'
	$(ROS2_VENV)/bin/python -m roboloc.ros2.build_interfaces --work $(ROS2_VENV)/build-interfaces
	touch $(ROS2_VENV)/bin/roboloc

setup: $(BIN)/roboloc

setup-ros2: $(ROS2_VENV)/bin/roboloc

demo: setup
	$(BIN)/roboloc demo --scenario all --out $(OUT)/demo

lint: setup
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/ruff format --check src tests benchmarks
	$(BIN)/mypy

# One pytest worker per core (pytest-xdist) for everything but the live ROS 1 / ROS 2 tests, then
# those alone, one after another: each starts a master or several nodes and plays a log in real
# time, and beside another test on a two-core machine it falls behind the playback.
WORKERS ?= auto
test: setup setup-ros2 lint
	$(BIN)/python -m pytest -n $(WORKERS) -m "not live" --durations=15
	$(BIN)/python -m pytest -m live --durations=5

# The same suite under coverage: line tracing makes it two to four times slower, which is why it
# is not what CI runs.
coverage: setup
	$(BIN)/python -m pytest --cov=roboloc --cov-report=term -q

# The config and pipeline fuzz tests with their large budgets (10,000 examples a config test
# instead of make test's 200, 2,000 message streams a pipeline test instead of 30: a few minutes
# per test); FUZZ_SEED picks the examples, so a run can be repeated.
FUZZ_SEED ?= 13
fuzz: setup
	ROBOLOC_HYPOTHESIS_PROFILE=fuzz $(BIN)/python -m pytest tests/config/test_fuzz.py \
		tests/localize/test_pipeline_fuzz.py -q -p no:cacheprovider \
		--hypothesis-seed=$(FUZZ_SEED) --hypothesis-show-statistics

# Memory and time over long runs (benchmarks/bench_soak.py): 10^7 measurements through one
# localizer, then roboloc run on 1, 6 and 24 h logs; about 40 minutes.  SOAK_ARGS shortens it,
# e.g. make soak SOAK_ARGS="--measurements 1000000 --hours 1 4".
SOAK_ARGS ?=
soak: setup
	$(BIN)/python benchmarks/bench_soak.py $(SOAK_ARGS)

bench: setup
	$(BIN)/python benchmarks/bench_core.py

clean:
	rm -rf $(VENV) $(ROS2_VENV) $(OUT) .pytest_cache .mypy_cache .ruff_cache
