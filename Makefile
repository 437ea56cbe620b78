# mem-maniskill: `make demo` and `make test` work on a fresh Debian 12/13 machine.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# `make demo`: the full loop (POMDP views, informed pushes, shipped CNABU weights) on a hard
# test scene whose informed push reveals hidden objects; `make demo-fusion`: classical fusion.
SEED ?= 200022
BUDGET ?= 8
OUT ?= runs/demo
FUSION_SEED ?= 3
FUSION_STEPS ?= 12

.PHONY: setup demo demo-fusion test lint bench clean

$(STAMP): pyproject.toml scripts/setup.sh scripts/setup_system.sh
	bash scripts/setup.sh $(VENV)
	touch $(STAMP)

setup: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/mem run --method pomdp-cnabu-informed --seed $(SEED) --budget $(BUDGET) --reveal --out $(OUT)

demo-fusion: $(STAMP)
	$(VENV)/bin/mem demo --seed $(FUSION_SEED) --steps $(FUSION_STEPS) --out runs/demo_fusion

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
