# SPDX-License-Identifier: LGPL-2.1-or-later
"""The seeded 300-case subset of bench/fuzz_intake.py (issue 19): every mutated mesh gets a
Surface or a one-line InputError naming a defect the mutation can cause; none raises anything
else or hangs."""

import importlib.util
import os

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _bench():
    spec = importlib.util.spec_from_file_location(
        "fuzz_intake", os.path.join(ROOT, "bench", "fuzz_intake.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
def test_300_seeded_mutations_get_clean_answers():
    bench = _bench()
    counts, rows = bench.run(300, seed=0, timeout_s=60.0)
    bad = [r for r in rows if r["kind"] != "clean"]
    assert counts["clean"] == 300, bad[:10]
    assert {r["mutation"] for r in rows} == set(bench.EXPECTED)  # every mutation was tried
    # the answers are not all alike: the mutations that break a mesh are refused
    assert {r["defect"] for r in rows if r["mutation"] in ("nan", "inf")} == {"unreadable"}
    assert {r["defect"] for r in rows if r["mutation"] == "drop_faces"} <= {"open",
                                                                          "nonmanifold"}
    assert {r["defect"] for r in rows if r["mutation"] in ("duplicate_faces", "soup",
                                                            "doubled_shell")} == {"ok"}
