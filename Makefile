# The project's commands. Each target installs what it needs into .venv first.
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: mission test test-slow test-faults lint bench study

$(STAMP): pyproject.toml
	python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	# matplotlib builds its font cache on first use: here, not inside a process's stop grace
	MPLBACKEND=Agg $(PY) -c "import matplotlib.pyplot"
	touch $@

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

test: lint
	$(VENV)/bin/pytest -m "not slow"

test-slow: $(STAMP)
	$(VENV)/bin/pytest -m slow

test-faults: $(STAMP)
	$(VENV)/bin/pytest -m faults

bench: $(STAMP)
	$(PY) -m bench

mission: $(STAMP)
	$(VENV)/bin/asr-swarm mission --scenario scenarios/paper.toml --out out/mission

study: $(STAMP)
	$(VENV)/bin/asr-swarm study --scenario scenarios/paper.toml \
		--methods iabc,abc,pso,lawnmower,levy --runs 100 --out out/study
