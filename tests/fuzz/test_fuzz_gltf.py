"""Hypothesis-driven mutations of real glTF/glb characters are accepted or refused, never a crash.

Each mutated file goes through the fuzz kind's target (load, sample, skin with normals, frame, rasterise) in
the harness's memory-limited worker (:class:`benchmarks.fuzz.Runner`), so a traceback, a MemoryError, a
native crash or a hang fails the test. The budget is small (about 120 inputs); ``run_kind("gltf", N)`` in
benchmarks/ runs thousands.
"""

from __future__ import annotations

import json
import struct

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from benchmarks.fuzz import ASSETS, Case, Runner
from benchmarks.fuzz import gltf as kind

pytestmark = pytest.mark.skipif(not ASSETS.is_dir(), reason=f"{ASSETS} is absent: the real glTF assets live beside "
                                                             "the repository")  # fmt: skip

_SMALL = ("SimpleSkin/SimpleSkin.gltf", "RiggedSimple/RiggedSimple.glb")
_SETTINGS = settings(max_examples=40, deadline=None, derandomize=True, database=None,
                     suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])  # fmt: skip

_json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**64), 2**64) | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=4), inner, max_size=3),
    max_leaves=8,
)  # fmt: skip


@pytest.fixture(scope="module")
def runner():
    with Runner("gltf", mem_gb=4.0, timeout_s=180.0) as r:  # the first case may compile the numba kernels
        yield r


def _source(rel: str) -> tuple[dict, bytes | None, bool]:
    data, _ = kind._asset(rel, ())
    if rel.endswith(".glb"):
        doc, blob = kind._split_glb(data)
        return doc, blob, True
    return json.loads(data), None, False


def _case(rel: str, doc: dict, blob: bytes | None, glb: bool, label: str) -> Case:
    text = kind._dump(doc)
    return Case(label, kind._glb(text, blob) if glb else text, ".glb" if glb else ".gltf")


def _assert_clean(runner, case: Case) -> None:
    got = runner.run(case)
    assert got.outcome in ("accepted", "refused"), f"{case.label}: {got.outcome} {got.cause}: {got.message}"


@_SETTINGS
@given(rel=st.sampled_from(_SMALL), data=st.data())
def test_a_field_set_to_any_json_value(runner, rel, data):
    doc, blob, glb = _source(rel)
    slots = list(kind._slots(doc))
    path, _ = slots[data.draw(st.integers(0, len(slots) - 1), label="slot")]
    value = data.draw(_json_values, label="value")
    kind._set(doc, path, value)
    _assert_clean(runner, _case(rel, doc, blob, glb, f"{rel} {kind._label(path)}={value!r}"[:200]))


@_SETTINGS
@given(rel=st.sampled_from(_SMALL), data=st.data())
def test_fields_deleted_or_indices_and_sizes_changed(runner, rel, data):
    doc, blob, glb = _source(rel)
    labels = []
    for _ in range(data.draw(st.integers(1, 3), label="mutations")):
        slots = list(kind._slots(doc))
        cand = [p for p, v in slots if isinstance(v, int) and not isinstance(v, bool)
                and (kind._is_index(p) or p[-1] in kind._SIZE_KEYS)]  # fmt: skip
        if cand and data.draw(st.booleans(), label="change a number"):
            path = data.draw(st.sampled_from(cand), label="number")
            kind._set(doc, path, data.draw(st.integers(-3, 2**33), label="to"))
        else:
            path = data.draw(st.sampled_from([p for p, _ in slots if p != ("asset",)]), label="delete")
            kind._set(doc, path, delete=True)
        labels.append(kind._label(path))
    _assert_clean(runner, _case(rel, doc, blob, glb, f"{rel} {' '.join(labels)}"))


@_SETTINGS
@given(rel=st.sampled_from(_SMALL), data=st.data())
def test_truncations_and_byte_flips(runner, rel, data):
    raw, _ = kind._asset(rel, ())
    buf = bytearray(raw)
    if data.draw(st.booleans(), label="truncate"):
        buf = buf[: data.draw(st.integers(0, len(buf) - 1), label="cut")]
    else:
        lo = 20 + struct.unpack_from("<I", raw, 12)[0] if rel.endswith(".glb") and data.draw(st.booleans()) else 0
        for at in data.draw(st.lists(st.integers(lo, len(buf) - 1), min_size=1, max_size=8), label="at"):
            buf[at] = data.draw(st.integers(0, 255), label="byte")
    _assert_clean(runner, Case(f"{rel} bytes", bytes(buf), ".glb" if rel.endswith(".glb") else ".gltf"))
