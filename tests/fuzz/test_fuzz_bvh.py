"""Fuzz kind ``bvh``: hypothesis-chosen mutations of a real clip, each accepted or refused, never a defect.

Every case runs in the harness's limited worker (4 GB, a time limit), as ``benchmarks/fuzz`` runs them.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from benchmarks.fuzz import ASSETS, Case, Runner, flip_bytes, truncate
from benchmarks.fuzz import bvh as kind

pytestmark = pytest.mark.skipif(not ASSETS.is_dir(), reason=f"{ASSETS} is absent: the fuzz seeds are its BVH clips")
OK = ("accepted", "refused")


@pytest.fixture(scope="module")
def runner():
    with Runner("bvh", mem_gb=4.0, timeout_s=30.0) as r:
        yield r


def _check(runner: Runner, case: Case) -> str:
    out = runner.run(case)
    assert out.outcome in OK, (case.label, out)
    return out.outcome


def test_the_unmutated_seeds_are_accepted(runner):
    # negative control: the seeds themselves are good clips, so a refusal below is the mutation's doing
    for data in kind.seeds():
        assert _check(runner, Case("seed", data, ".bvh")) == "accepted"


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2), at=st.floats(0.0, 1.0), new=st.binary(min_size=0, max_size=12),
       drop=st.integers(0, 12))  # fmt: skip
def test_byte_edits_anywhere(runner, seed, at, new, drop):
    data = kind.seeds()[seed]
    i = int(at * len(data))
    _check(runner, Case("edit", data[:i] + new + data[i + drop :], ".bvh"))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(which=st.sampled_from([m for _, m in kind.MUTATIONS]), seed=st.integers(0, 2), rng_seed=st.integers(0, 2**32))
def test_the_kinds_mutations(runner, which, seed, rng_seed):
    data = kind.seeds()[seed]
    rng = np.random.default_rng(rng_seed)
    label, out = which(rng, data if which in (truncate, flip_bytes) else data.decode())
    _check(runner, Case(label, out if isinstance(out, bytes) else out.encode(), ".bvh"))


@pytest.mark.parametrize("mutation", [kind._deep, kind._siblings, kind._declared_frames, kind._zero_skeleton,
                                      kind._long_clip])  # fmt: skip
def test_each_hostile_structure(runner, mutation):
    rng = np.random.default_rng(0)
    for _ in range(3):  # each picks a size at random: 100 to 5000 joints deep, 300 to 2000 siblings...
        label, text = mutation(rng, kind.seeds()[0].decode())
        assert _check(runner, Case(label, text.encode(), ".bvh")) == "refused" or label == "deep×100"
