# Two commands do all the set-up on a fresh machine with Python 3.11+ and make:
#   make run    create .venv on first use, install swarmsim, run python -m swarmsim.run --arena 20
#   make test   same set-up, then python -m pytest on TEST_WORKERS processes (pytest-xdist; 2 by default)
#   make screenshot   docs/figures/viewer.png: the viewer on the default run at t = 25 (needs a Vulkan driver)
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# The suite on both of CI's two cores; TEST_WORKERS=0 runs it in this one process.
TEST_WORKERS ?= 2

.PHONY: run test tables scaling bench screenshot clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[test]"
	$(VENV)/bin/rerun analytics disable >/dev/null 2>&1 || true
	touch $(STAMP)

run: $(STAMP)
	$(PY) -m swarmsim.run --arena 20 $(ARGS)

test: $(STAMP)
	$(PY) -m pytest -n $(TEST_WORKERS) $(ARGS)

tables: $(STAMP)
	$(PY) -m swarmsim.experiments tables --trials 100 --out results/tables $(ARGS)

scaling: $(STAMP)
	$(PY) -m swarmsim.experiments scaling --rs 3 --agents 16 --trials 100 --out results/scaling $(ARGS)

screenshot: $(STAMP)
	$(PY) -m swarmsim.ui.screenshot $(ARGS)

bench: $(STAMP)
	$(PY) benchmarks/step_cost.py $(ARGS)

clean:
	rm -rf $(VENV) results .pytest_cache .numba_cache
