# Two commands: `make run` sets everything up and runs the built-in scenario t3; `make test` runs the suite.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
SCENARIO ?= t3
ARGS ?=

.PHONY: run test test-fast setup lint bench clean browser netns-tools

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test]'
	@# bytecode once: every agent process would otherwise compile our modules at start-up when
	@# PYTHONDONTWRITEBYTECODE is set (launch at N = 30: x0.85); a stale .pyc is simply not used
	$(BIN)/python -m compileall -q agents comms world viz experiments >/dev/null
	touch $(STAMP)

setup: $(STAMP)

run: $(STAMP)
	$(BIN)/rasteirinho run $(SCENARIO) $(ARGS)

test: $(STAMP) browser netns-tools
	$(BIN)/ruff check .
	$(BIN)/mypy
	$(BIN)/pytest -q

# The quick loop: lint and the unit and in-process tests of single modules (no real processes).
FAST := tests/test_messages.py tests/test_control.py tests/test_planners.py tests/test_perception.py \
	tests/test_localization.py tests/test_scenario.py tests/test_perturb.py tests/test_camera.py \
	tests/test_planner_scenarios.py tests/test_roster.py tests/test_layout.py tests/test_relay.py tests/test_guard.py tests/test_pipeline.py
test-fast: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy
	$(BIN)/pytest -q $(FAST)

# Headless Chromium for the web-viewer test (Debian's package; needs root, else the test says why it skips)
browser:
	@command -v chromium >/dev/null 2>&1 || { [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1 && \
	  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null) || \
	  echo "chromium not installed: the web viewer test will be skipped"; }

# nftables for the namespace tests' packet loss (tests/test_netns.py; Debian's package; needs root, else
# those tests say why they skip)
netns-tools:
	@command -v nft >/dev/null 2>&1 || { [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1 && \
	  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq nftables >/dev/null) || \
	  echo "nftables not installed: the namespace loss tests will be skipped"; }

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy  # typecheck: the packages [tool.mypy] lists

bench: $(STAMP)
	for b in bench/*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) out .pytest_cache .hypothesis
