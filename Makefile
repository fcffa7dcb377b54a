# SPDX-License-Identifier: LGPL-2.1-or-later
# make demo   install what is missing, then run the built-in example in freecadcmd (demo-out/)
# make test   install the same plus test tools, then run every test (lint, core, CLI, FreeCAD, GUI)
# make test-fast  the same install, then lint + the core and CLI tests not marked slow (minutes)
# make bench  benchmarks against peers (TetGen vs fTetWild, our FEM vs CalculiX); slow
.PHONY: setup setup-test demo test test-fast lint bench clean

FREECADCMD ?= freecadcmd

setup:
	@bash tools/setup.sh

setup-test:
	@bash tools/setup.sh --test

demo: setup
	@mkdir -p demo-out
	@$(FREECADCMD) tools/demo.py
	@test -f demo-out/summary.json && echo "demo: results in demo-out/"

test: setup-test
	@bash tools/run_tests.sh

test-fast: setup-test
	@bash tools/run_tests.sh fast

lint: setup-test
	@bash tools/run_tests.sh lint

bench: setup
	@/usr/bin/python3 bench/tetra.py
	@/usr/bin/python3 bench/fem_vs_ccx.py

clean:
	rm -rf demo-out .pytest_cache tests-out
