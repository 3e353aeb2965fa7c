# make demo: simulate a strip, replay it through the monitor, print kappa1 against the truth.
# make test: the whole test suite (CI).  make check: lint and the unit tests, under a minute.
# make coverage: the whole suite with line coverage of radist_ros.  All create .venv first.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
ROS := build/ros
ROS_STAMP := $(ROS)/.built
DEMO := build/demo

.PHONY: demo test check coverage bench clean browser

$(STAMP): requirements.txt requirements-dask.txt setup.py
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -r requirements.txt \
		-r requirements-dask.txt
	$(BIN)/python -m pip install --quiet --disable-pip-version-check --no-deps \
		--no-build-isolation -e .
	touch $@

# ROS 2 Jazzy wheels and the radist_msgs interfaces built with colcon (scripts/build_interfaces.py)
$(ROS_STAMP): $(STAMP) requirements-ros.txt msg_defs/CMakeLists.txt msg_defs/package.xml \
		$(wildcard msg_defs/msg/*.msg) scripts/build_interfaces.py
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -r requirements-ros.txt
	$(BIN)/python scripts/build_interfaces.py --out $(ROS)
	touch $@

demo: $(ROS_STAMP)
	rm -rf $(DEMO)
	$(BIN)/radist simulate --out $(DEMO)/flight --corner-px 15 --seed 1
	. $(ROS)/env.sh && $(BIN)/python scripts/demo_live.py $(DEMO)/flight --rate 2
	$(BIN)/radist replay $(DEMO)/flight --params config/monitor.yaml --out $(DEMO)/replay

# A chromium renders report.html in the report test. One on PATH is used; as root (CI) Debian's
# is installed and a failure stops the run; a user without root and without one gets the
# browser test skipped with its reason (test/offline/test_report.py).
browser:
	@command -v chromium >/dev/null || command -v chromium-browser >/dev/null || \
	if [ "$$(id -u)" = 0 ]; then \
		apt-get install -y -q chromium >/dev/null || \
		(apt-get update -q >/dev/null && apt-get install -y -q chromium >/dev/null); \
	else echo 'make: no chromium on PATH and not root: the browser test will be skipped'; fi

test: $(ROS_STAMP) browser
	$(BIN)/ruff check .
	. $(ROS)/env.sh && $(BIN)/python -m pytest -q test

# markers (pyproject.toml): slow = end-to-end strips, ros = rclpy and radist_msgs, browser
check: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q test -m 'not slow and not ros and not browser'

coverage: $(ROS_STAMP) browser
	. $(ROS)/env.sh && $(BIN)/python -m pytest -q test --cov=radist_ros --cov-report=term

bench: $(STAMP)
	$(BIN)/pip install -q -r requirements-bench.txt  # pycolmap: benchmark-only
	# gtsam: benchmark-only (scripts/bench_solvers.py); its wheel asks for pytest>=9, which
	# it does not import, so its dependencies (numpy) are taken from the venv as they are
	$(BIN)/pip install -q --no-deps gtsam==4.3.0
	$(BIN)/python scripts/bench_accuracy.py
	$(BIN)/python scripts/bench_latency.py
	$(BIN)/python scripts/bench_throughput.py
	$(BIN)/python scripts/bench_r5_lens.py
	$(BIN)/python scripts/bench_brighton.py
	$(BIN)/python scripts/bench_realistic.py
	$(BIN)/python scripts/bench_real.py
	$(BIN)/python scripts/bench_block.py
	$(BIN)/python scripts/bench_change.py
	$(BIN)/python scripts/bench_vs_colmap.py
	$(BIN)/python scripts/bench_models.py
	$(BIN)/python scripts/bench_lines.py
	$(BIN)/python scripts/bench_window.py
	$(BIN)/python scripts/bench_solvers.py

clean:
	rm -rf build out $(VENV)
