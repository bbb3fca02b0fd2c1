"""Mutated shot files over real characters are read or refused cleanly: never a crash, a blow-up or a hang.

Hypothesis places arbitrary JSON values at any field of valid seed shots (and the harness's own mutations run
from seeds it draws); each case runs in the fuzz harness's limited worker, as ``drawover stylize`` would open it.
"""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from benchmarks.fuzz import ASSETS, Case, Runner

pytestmark = pytest.mark.skipif(not ASSETS.is_dir(), reason="needs ../shared/assets (seed shots use it)")

_json = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=20),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=8,
)


@pytest.fixture(scope="module")
def runner():
    with Runner("shot", mem_gb=4.0, timeout_s=60) as r:
        yield r


@pytest.fixture(scope="module")
def kind():
    from benchmarks.fuzz import shot

    return shot


def _ok(outcome) -> None:
    assert outcome.outcome in ("accepted", "refused"), outcome


def test_the_seed_shots_are_accepted(runner, kind):
    # the negative control: a harness that refused everything would pass the tests below
    png = kind._drawing()
    for i, seed in enumerate(kind._seeds()):
        o = runner.run(Case(f"seed {i}", json.dumps(seed).encode(), ".json", (("d.png", png),)))
        assert o.outcome == "accepted", o


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed_index=st.integers(0, 2), where=st.integers(0, 10**6), value=_json)
def test_any_value_at_any_field_is_read_or_refused(runner, kind, seed_index, where, value):
    d = copy.deepcopy(kind._seeds()[seed_index])
    paths = kind._paths(d)
    path = paths[where % len(paths)]
    kind._parent(d, path)[path[-1]] = value
    text = json.dumps(d, allow_nan=True)
    _ok(runner.run(Case(f"set {path}={value!r:.40}", text.encode(), ".json", (("d.png", kind._drawing()),))))


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**32 - 1))
def test_the_harness_mutations_are_read_or_refused(runner, kind, seed):
    case = next(kind.cases(np.random.default_rng(seed), 1))
    _ok(runner.run(case))
