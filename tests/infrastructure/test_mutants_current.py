"""Every mutant of ``tools/mutate.py`` still applies to the code: its original snippet occurs exactly
once in its file (docs/mutation.md). A change that moves a formula (into a compiled kernel, another
module) must move its mutant with it; otherwise the mutation run silently stops testing that term
(seven had gone stale that way: the advection's upwind side, the contact and face wall shears, the
face law's pressure force, the TVD correction, the held inflow enthalpy, the contact opening)."""

import os
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(ROOT, "tools"))
import mutate  # noqa: E402


@pytest.mark.parametrize("mutant", mutate.MUTANTS, ids=lambda m: m.id)
def test_mutant_snippet_occurs_once(mutant):
    with open(os.path.join(ROOT, mutant.file), encoding="utf-8") as f:
        count = f.read().count(mutant.original)
    assert count == 1, f"{mutant.id}: its snippet occurs {count} times in {mutant.file}; update tools/mutate.py"


def test_mutants_have_tests_that_exist():
    for mutant in mutate.MUTANTS:
        for test in mutant.tests:
            assert os.path.exists(os.path.join(ROOT, test.split("::")[0])), (mutant.id, test)
