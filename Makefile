# Quick start:  make demo  (simulate I2A, reconstruct with the recommended method, print scores, write a plot)
#               make test  (the whole test suite)
# Both create the virtual environment .venv and install limbkin into it on first use.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test bench reproduce pendulum walking sd-calibration clean results

$(STAMP): pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -c constraints.txt -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/limbkin demo --out limbkin-demo

# one pytest worker per core (at most 4: each worker compiles the kernels it needs once); an idle
# worker takes tests queued for another (worksteal); the 10 slowest tests are listed at the end
test: $(STAMP)
	$(PY) -m pytest -n auto --maxprocesses 4 --dist worksteal --durations 10

reproduce: $(STAMP)
	$(VENV)/bin/limbkin reproduce --table 4
	$(VENV)/bin/limbkin reproduce --table 5

# the speed figures (benchmarks/README.md) and the research drivers of experiments/ (README there)
bench: $(STAMP)
	$(PY) benchmarks/bench.py

pendulum: $(STAMP)
	$(PY) experiments/pendulum.py

walking: $(STAMP)
	$(PY) experiments/walking.py

sd-calibration: $(STAMP)
	$(PY) experiments/sd_calibration.py

clean:
	rm -rf $(VENV) limbkin-demo .pytest_cache

# regenerate docs/results/*.md and docs/choosing-a-method.md from the experiments (long: the
# simulation study's 10 runs of 50 s per table row; RUNS=, DURATION= make it smaller)
RUNS ?= 10
DURATION ?= 50
results: $(STAMP)
	$(PY) experiments/make_results.py --runs $(RUNS) --duration $(DURATION)
