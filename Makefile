# Everything a fresh machine needs: `make run` and `make test` each create .venv on first use.
PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
OUT    ?= runs

.PHONY: install run test test-fast lint bench clean

install: $(STAMP)

$(STAMP): setup.cfg pyproject.toml constraints.txt
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip setuptools wheel
	$(PY) -m pip install --quiet -c constraints.txt torch==2.13.0 -e '.[tests]'
	touch $(STAMP)

run: install
	$(PY) -m reef_sb3.rollout --out $(OUT)/rollout

test: install
	$(PY) -m ruff check .
	$(PY) -m pytest -q -p no:cacheprovider; rc=$$?; if [ $$rc -eq 5 ]; then echo "no tests collected"; exit 0; fi; exit $$rc

bench: install
	$(PY) bench/env_speed.py
	$(PY) bench/auv_physics.py
	$(PY) bench/moe_memory.py

clean:
	rm -rf $(VENV) $(OUT) build *.egg-info
