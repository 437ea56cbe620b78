# mem-maniskill: `make demo` and `make test` work on a fresh Debian 12/13 machine.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
SEED ?= 3
STEPS ?= 12
OUT ?= runs/demo

.PHONY: setup demo test lint bench clean

$(STAMP): pyproject.toml scripts/setup.sh scripts/setup_system.sh
	bash scripts/setup.sh $(VENV)
	touch $(STAMP)

setup: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/mem demo --seed $(SEED) --steps $(STEPS) --out $(OUT)

test: $(STAMP)
	$(PY) -m pytest -q

lint: $(STAMP)
	$(VENV)/bin/ruff check mem_maniskill tests
	$(VENV)/bin/ruff format --check mem_maniskill tests

bench: $(STAMP)
	$(VENV)/bin/mem bench fusion
	$(VENV)/bin/mem bench env
	$(VENV)/bin/mem bench vig
	$(VENV)/bin/mem bench plan --seed 200003

clean:
	rm -rf $(VENV) runs
