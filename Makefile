# Two commands for a fresh machine: `make run` (the default scene on 2 ranks) and
# `make test` (the whole test suite, serial and under mpiexec -n 2).  Both set up first.
PY := .venv/bin/python
NP ?= 2
STAMP := .venv/.clot_petsc-built
TEST_STAMP := .venv/.clot_petsc-test-tools
SOURCES := $(wildcard csrc/*.pyx) setup.py pyproject.toml run/setup.sh

.PHONY: setup run test bench clean

$(STAMP): $(SOURCES)
	bash run/setup.sh
	touch $(STAMP)

setup: $(STAMP)

$(TEST_STAMP): $(STAMP) run/setup.sh
	bash run/setup.sh --test
	touch $(TEST_STAMP)

# `make run`: the default scene (SCENE, the same as clot_petsc.cli.DEFAULT_SCENE) into
# results/SCENE (replacing an earlier `make run`'s files there), then its figures and the
# animation clot.gif.  `make run SCENE=thesis_re346_f1e5 ARGS='time.steps=4000'` runs another.
SCENE ?= carotid_soft_clot
OUT ?= results/$(SCENE)
run: $(STAMP)
	run/mpiexec -n $(NP) $(PY) -m clot_petsc run $(SCENE) output.plots=false $(ARGS) --out $(OUT) --overwrite
	$(PY) -m clot_petsc plot $(OUT) --gif

test: $(STAMP) $(TEST_STAMP)
	$(PY) -m pytest -q tests

bench: $(STAMP)
	$(PY) bench/fluid_step.py

clean:
	rm -rf build .venv src/*.egg-info src/clot_petsc/_*.so src/clot_petsc/_*.c csrc/*.c
