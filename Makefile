# The project's commands. Each target installs what it needs into .venv first.
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: mission test test-slow test-faults test-vcan test-vcan-quick lint bench mutation study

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

# Two workers, a test file each at a time (its module fixtures stay shared): most system
# tests wait on timers and processes, so two at once take 0.63 of the time, measured
test: lint
	$(VENV)/bin/pytest -m "not slow and not faults" -n 2 --dist loadfile

test-slow: $(STAMP)
	$(VENV)/bin/pytest -m slow

test-faults: $(STAMP)
	$(VENV)/bin/pytest -m faults

bench: $(STAMP)
	$(PY) -m bench

# Mutation testing ([tool.mutmut] in pyproject.toml) with one worker, as the machine is
# shared; it resumes where it stopped. A subset: make mutation MUTANTS='protocol.thrusters*'.
# Prints per module: killed (a timeout counts) / mutants run against tests, the kill rate,
# and the mutants no test reached (code that runs at import time, such as the acoustic
# codec's field packers, is never seen to be reached: mutmut cannot judge it).
MUTANTS ?=
mutation: $(STAMP)
	$(VENV)/bin/mutmut run --max-children 1 $(MUTANTS)
	@$(VENV)/bin/mutmut results --all true | awk -F': ' ' \
		function row(m, k, n, u) { return sprintf("%-34s %5d / %-5d %5.1f%%   no test: %d", \
			m, k, n, n ? 100 * k / n : 0, u) } \
		$$2 != "not checked" { m = $$1; sub(/^ +/, "", m); sub(/\.x[_ǁ].*/, "", m); seen[m] = 1; \
			if ($$2 == "no tests") { u[m]++; U++ } else { n[m]++; N++ } \
			if ($$2 == "killed" || $$2 == "timeout") { k[m]++; K++ } } \
		END { for (m in seen) print row(m, k[m], n[m], u[m]) | "sort"; close("sort"); \
			print row("kill rate", K, N, U) }'

mission: $(STAMP)
	$(VENV)/bin/asr-swarm mission --scenario scenarios/paper.toml --out out/mission

study: $(STAMP)
	$(VENV)/bin/asr-swarm study --scenario scenarios/paper.toml \
		--methods iabc-paper,iabc,abc,pso,homing,bayes,lawnmower,levy,solo --runs 100 --out out/study

# The vcan tests (none skipped) and a short paper mission on the kernel's vcan, inside a
# VM whose kernel has it (scripts/vcan-vm.sh: root, for apt and qemu). About 10 min under
# software emulation; test-vcan-quick, the tests alone, about 2 (CI runs it).
test-vcan: $(STAMP)
	scripts/vcan-vm.sh scripts/vm/suite.sh

test-vcan-quick: $(STAMP)
	scripts/vcan-vm.sh scripts/vm/suite.sh tests
