#!/usr/bin/env bash
# SPDX-License-Identifier: LGPL-2.1-or-later
# Runs every test suite and ends with one summary line "tests: N passed, M failed".
#   tools/run_tests.sh            lint + core (pytest) + CLI (pytest, starts FreeCAD's Python with
#                                 FreeCAD imported) + FreeCAD (freecadcmd -t) + GUI (Xvfb)
#   tools/run_tests.sh lint|core|cli|freecad|gui   one stage
#   tools/run_tests.sh fast       lint + core and CLI without the tests marked slow, with the 15
#                                 slowest listed (make test-fast)
set -uo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
OUT="$ROOT/tests-out"; mkdir -p "$OUT"
TOOLS="${HOME}/.local/share/FreeCAD/StressReliefTools"
STAGES=("${@:-lint core cli freecad gui}")
# shellcheck disable=SC2206
STAGES=(${STAGES[*]})
passed=0; failed=0; rc=0

stage_lint() {
  echo "== lint (ruff)"
  if PYTHONPATH="$TOOLS" "$TOOLS/bin/ruff" check --quiet .; then passed=$((passed + 1));
  else failed=$((failed + 1)); rc=1; fi
}
# pytest LOG ARGS...: one pytest run under FreeCAD's Python, its counts added to the totals
run_pytest() {
  local log="$OUT/$1.log"; shift
  /usr/bin/python3 -m pytest -q -p no:cacheprovider "$@" 2>&1 | tee "$log"
  local r=${PIPESTATUS[0]}
  local line; line=$(grep -E "[0-9]+ (passed|failed)" "$log" | tail -1)
  local p f; p=$(grep -oE "[0-9]+ passed" <<<"$line" | grep -oE "[0-9]+"); f=$(grep -oE "[0-9]+ (failed|error)" <<<"$line" | grep -oE "[0-9]+" | awk '{s+=$1} END {if (NR) print s}')
  passed=$((passed + ${p:-0})); failed=$((failed + ${f:-0}))
  if [ "$r" != 0 ]; then rc=1; [ -z "$line" ] && failed=$((failed + 1)); fi
}
stage_core() {
  echo "== core tests (pytest under FreeCAD's Python, no FreeCAD import)"
  run_pytest core tests/core
}
stage_cli() {
  echo "== CLI tests (pytest; each test starts the stressrelief command in FreeCAD's Python)"
  run_pytest cli tests/cli
}
stage_fast() {
  stage_lint
  echo "== fast tier: core and CLI tests not marked slow (the 15 slowest are listed)"
  run_pytest fast tests/core tests/cli -m "not slow" --durations=15
}
stage_freecad() {
  echo "== FreeCAD tests (freecadcmd -t TestStressRelief)"
  freecadcmd -t TestStressRelief 2>&1 | grep -vE "^\s*\(?[0-9]+ ?%\)?\s*$" | tee "$OUT/freecad.log"
  local r=${PIPESTATUS[0]}
  local n; n=$(grep -oE "^Ran [0-9]+ test" "$OUT/freecad.log" | grep -oE "[0-9]+" | tail -1)
  local bad; bad=$(grep -oE "(failures|errors)=[0-9]+" "$OUT/freecad.log" | grep -oE "[0-9]+" | awk '{s+=$1} END {if (NR) print s}')
  passed=$((passed + ${n:-0} - ${bad:-0})); failed=$((failed + ${bad:-0}))
  if [ "$r" != 0 ] || [ -z "$n" ]; then rc=1; [ -z "$bad" ] && failed=$((failed + 1)); fi
}
stage_gui() {
  echo "== GUI tests (freecad under Xvfb)"
  QTWEBENGINE_DISABLE_SANDBOX=1 timeout 900 xvfb-run -a -s "-screen 0 1600x1200x24" \
    freecad "$ROOT/tests/gui/run_gui_tests.py" 2>&1 | tee "$OUT/gui.log"
  local r=${PIPESTATUS[0]}
  local n; n=$(grep -oE "^GUI: [0-9]+ passed, [0-9]+ failed" "$OUT/gui.log" | tail -1)
  local p f; p=$(awk '{print $2}' <<<"$n"); f=$(awk '{print $4}' <<<"$n")
  passed=$((passed + ${p:-0})); failed=$((failed + ${f:-0}))
  if [ "$r" != 0 ] || [ -z "$n" ]; then rc=1; [ -z "$n" ] && failed=$((failed + 1)); fi
}

for s in "${STAGES[@]}"; do "stage_$s"; done
echo
echo "tests: ${passed} passed, ${failed} failed"
exit "$rc"
