# Every target builds .venv first (tools/bootstrap.sh: a no-op when nothing changed).
VENV := .venv
PY := $(VENV)/bin/python
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST

.PHONY: venv run test bench faults clean

venv:
	bash tools/bootstrap.sh

run: venv  ## the main job: reproduce the paper (Tables 2-4, Figures 4-11) into runs/<timestamp>/
	$(VENV)/bin/dvsa paper

test: venv  ## the whole test suite
	$(PY) -m pytest

bench: venv  ## every benchmark, one table, JSON under bench/results/ (about 10 min)
	$(PY) bench/run_all.py

faults: venv  ## inject every fault into a running graph: one table, bench/results/faults.json
	$(PY) bench/faults.py

soak: venv  ## the full realtime graph for 10 minutes, a stiffness switch every second
	$(PY) bench/bench_soak.py --json bench/results/soak.json

clean:
	rm -rf $(VENV) build install log .pytest_cache
