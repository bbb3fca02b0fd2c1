"""Fuzz kind ``drawing``: hypothesis-chosen damage to PNG, JPEG and SVG drawings, each accepted or refused.

Every case runs in the harness's limited worker (4 GB, a time limit), as ``benchmarks/fuzz`` runs them.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from benchmarks.fuzz import Case, Runner, flip_bytes, truncate
from benchmarks.fuzz import drawing as kind

OK = ("accepted", "refused")
SMALL = [s for s in kind.seeds() if s[0] != "char2"]  # the generated seeds (the asset one is slower and optional)
_settings = settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


@pytest.fixture(scope="module")
def runner():
    with Runner("drawing", mem_gb=4.0, timeout_s=30.0) as r:
        yield r


def _case(label: str, data: bytes, suffix: str, size=(kind.W, kind.H)) -> Case:
    return Case(label, data, suffix, (("camera", b"%dx%d" % size),))


def _check(runner: Runner, case: Case) -> str:
    out = runner.run(case)
    assert out.outcome in OK, (case.label, out)
    return out.outcome


def test_the_unmutated_seeds_are_accepted(runner):
    # negative control: every seed is a good drawing, so a refusal below is the damage's doing
    for name, data, suffix, size in kind.seeds():
        assert _check(runner, _case(name, data, suffix, size)) == "accepted", name


@_settings
@given(seed=st.integers(0, len(SMALL) - 1), at=st.floats(0.0, 1.0), new=st.binary(max_size=16), drop=st.integers(0, 16))
def test_byte_edits_anywhere(runner, seed, at, new, drop):
    name, data, suffix, size = SMALL[seed]
    i = int(at * len(data))
    _check(runner, _case(f"{name}:edit", data[:i] + new + data[i + drop :], suffix, size))


@_settings
@given(seed=st.integers(0, len(SMALL) - 1), rng_seed=st.integers(0, 2**32),
       op=st.sampled_from(["png-chunk", "jpeg-sof", "flip", "truncate"]))  # fmt: skip
def test_chunk_and_header_damage(runner, seed, rng_seed, op):
    name, data, suffix, size = SMALL[seed]
    rng = np.random.default_rng(rng_seed)
    if op == "png-chunk" and suffix != ".png" or op == "jpeg-sof" and suffix not in (".jpg", ".jpeg"):
        op = "flip"
    fn = {"png-chunk": kind._png_chunk, "jpeg-sof": kind._jpeg_sof, "flip": flip_bytes, "truncate": truncate}
    label, out = fn[op](rng, data)
    _check(runner, _case(f"{name}:{label}", out, suffix, size))


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(rng_seed=st.integers(0, 2**32))
def test_hostile_svgs(runner, rng_seed):
    label, data = kind._svg_bomb(np.random.default_rng(rng_seed), kind.SVG_BOMBS)  # runaways: see tests/io
    _check(runner, Case(label, data, ".svg"))


@pytest.mark.parametrize("which", ["header-60000", "decodes-13000"])
def test_raster_bombs(runner, which):
    rng = np.random.default_rng(0)
    case = next(c for c in iter(lambda: kind._raster_bomb(rng), None) if c.label == f"png:{which}")
    assert _check(runner, case) == "refused"
