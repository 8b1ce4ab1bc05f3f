# Everything a fresh machine needs: `make run` and `make test` each create .venv on first use.
PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
OUT    ?= runs

.PHONY: install run rollout test bench figures tune-auv clean

install: $(STAMP)

$(STAMP): setup.cfg pyproject.toml constraints.txt
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip setuptools wheel
	$(PY) -m pip install --quiet -c constraints.txt torch==2.13.0 -e '.[tests]'
	touch $(STAMP)

QUICK  := -f $(OUT)/logs -tb $(OUT)/tb --seed 0 --verbose 0 -P  # -P: a progress bar with an ETA

# The main job on an embedded default: cDDQN and the MoE on the fixed grid (zoo_configs/quick),
# then both policies' per-task returns on the train and test tasks (about 3 minutes, 2 cores).
run: install
	$(PY) -m reef_sb3.train --algo ddqn --env ReefGrid-Fixed-v0 -conf zoo_configs/quick/ddqn.yml $(QUICK)
	$(PY) -m reef_sb3.train --algo moe --env ReefGrid-Fixed-v0 -conf zoo_configs/quick/moe.yml $(QUICK)
	$(PY) -m reef_sb3.enjoy --algo ddqn --env ReefGrid-Fixed-v0 -f $(OUT)/logs --episodes-per-task 5
	$(PY) -m reef_sb3.enjoy --algo moe --env ReefGrid-Fixed-v0 -f $(OUT)/logs --episodes-per-task 5

# The README's figures: the quick fixed-grid experiment (about 4 minutes on 2 cores), its report
# (5,000 bootstrap repetitions), copied to docs/figures/.
EXPERIMENT := $(OUT)/minigrid-fixed-quick
figures: install
	$(PY) -m reef_sb3.experiments run minigrid-fixed --preset quick --out $(EXPERIMENT) --workers 2
	$(PY) -m reef_sb3.experiments report $(EXPERIMENT) --reps 5000
	mkdir -p docs/figures
	cp $(EXPERIMENT)/report/*.png $(EXPERIMENT)/report/summary.md docs/figures/

# The Optuna study behind zoo_configs/ddqn.yml's ReefAUV-v0 entry (zoo_configs/tuned/): the
# train-task IQM at 250k steps, 12 trials in all; more processes share the study: start
# `make tune-auv`, then others once it has printed its "Study ..." line (docs/tuning.md).
TUNE := $(OUT)/tuning
tune-auv: install
	$(PY) -m reef_sb3.train --algo ddqn --env ReefAUV-v0 -conf zoo_configs/ddqn.yml -optimize \
	  --max-total-trials 12 -n 250000 --n-evaluations 5 --eval-episodes 3 --sampler tpe \
	  --pruner median --n-startup-trials 5 -f $(TUNE) --seed 0 --verbose 0

rollout: install
	$(PY) -m reef_sb3.rollout --out $(OUT)/rollout

test: install
	$(PY) -m ruff check .
	$(PY) -m pytest -q -p no:cacheprovider; rc=$$?; if [ $$rc -eq 5 ]; then echo "no tests collected"; exit 0; fi; exit $$rc

bench: install
	$(PY) bench/env_speed.py
	$(PY) bench/auv_physics.py
	$(PY) bench/moe_memory.py
	$(PY) bench/pipeline_speed.py
	$(PY) bench/subproc_batches.py
	$(PY) bench/onboard.py

clean:
	rm -rf $(VENV) $(OUT) build *.egg-info
