"""export_stylized's blemishes (issue 16, part 4), each against a truth computed here.

* re-stylizing a stylized file: the new targets' names are unique in every mesh;
* offsets below ``ZERO_OFFSET`` of the mesh's size are stored as zero, sparse, so a drawing confined to
  one region costs its moving vertices and no more;
* the other clips' weight outputs that had to be rewritten are removed (the Khronos glTF validator finds
  nothing new against the source; it runs through node when the npm package is installed);
* channels the edit left alone keep the source clip's keys, and play the source's motion between frames.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import subprocess
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from drawover.io import gltf_export, gltf_tidy
from drawover.io.gltf_export import ZERO_OFFSET, export_stylized
from drawover.io.gltf_keys import kept_keys
from drawover.io.gltf_read import load_gltf
from drawover.rig.animation import Channel, evaluate_channel, sample_animation
from drawover.rig.clip import Clip
from drawover.rig.skinning import pose_clip
from tests.io.test_gltf_export import (
    CASES,
    NAMES,
    _alpha,
    _edited_clip,
    _height,
    _offsets,
    _raw_json,
    _reference_vertices,
)


def _played(path: Path, clip_name: str = "stylized") -> tuple[object, np.ndarray]:
    """The file's character and its clip's vertices at the clip's frame keys (as a player shows them)."""
    back = load_gltf(path)
    anim = back.animation(clip_name)
    keys = next(c for c in anim.channels if c.path == "weights").times
    return back, pose_clip(back, sample_animation(anim, back.skeleton, 24.0, back.mesh.morph_default, times=keys))


# --------------------------------------------------------------------------------------------------
# 1. unique target names
# --------------------------------------------------------------------------------------------------


def test_restylized_file_gets_unique_target_names(assets, tmp_path) -> None:
    fox = load_gltf(assets / "Fox" / "Fox.glb")
    clip = fox.clip(0, 24.0)
    alpha = _alpha(clip.n_frames)
    first = tmp_path / "first.glb"
    names = ["drawover_f0012", "drawover_f0012_2"]  # run.py's names for two drawings of frame 12
    off1 = _offsets(fox, np.random.default_rng(1))
    assert export_stylized(fox, first, clip=clip, offsets=off1, alpha=alpha, example_names=names) == names
    again = load_gltf(first)
    off2 = _offsets(fox, np.random.default_rng(2))
    second = tmp_path / "second.glb"
    got = export_stylized(
        again,
        second,
        clip=again.clip("stylized", 24.0),
        offsets=off2,
        alpha=alpha,
        example_names=["drawover_f0012", "drawover_f0030"],
    )
    assert got == ["drawover_f0012_3", "drawover_f0030"]  # the taken name moves on, the free one stays
    gl, _ = _raw_json(second)
    for mesh in gl["meshes"]:
        target_names = mesh["extras"]["targetNames"]
        assert len(set(target_names)) == len(target_names) == len(mesh["primitives"][0]["targets"])
        assert target_names == [*names, *got]
    back = load_gltf(second)
    assert back.mesh.morph_names == (*names, *got)
    # the renamed targets are the second export's offsets, in order (float32 as stored)
    np.testing.assert_array_equal(back.mesh.morph_positions[2:], off2.astype(np.float32))
    np.testing.assert_array_equal(back.mesh.morph_positions[:2], off1.astype(np.float32))


# --------------------------------------------------------------------------------------------------
# 2. tiny offsets are zero, stored sparse
# --------------------------------------------------------------------------------------------------


def _region_offsets(character, rng: np.random.Generator, residue: float) -> tuple[np.ndarray, np.ndarray]:
    """A drawing's change on the vertices near one extreme vertex (a hand), plus a faint residue everywhere.

    The residue is what a solver leaves where nothing was drawn: each vertex's offset has length
    ``residue`` x the mesh's size (random directions). Returns ``(2, V, 3)`` offsets and the region mask.
    """
    p = character.mesh.positions
    size = float(np.ptp(p, axis=0).max())
    r = np.linalg.norm(p - p[np.argmax(p[:, 0])], axis=1) / (0.25 * size)
    region = r < 1
    bump = np.where(region, (1 - np.minimum(r, 1)) ** 2, 0.0)
    change = 0.03 * size * (0.2 + bump[:, None]) * np.sin(p * 7 / size + 1.0) * region[:, None]
    noise = rng.normal(size=(2, *p.shape))
    noise *= residue * size / np.linalg.norm(noise, axis=-1, keepdims=True)
    return np.stack([change, 0.5 * change]) + noise, region


@pytest.mark.parametrize("rel", ["RobotExpressive/RobotExpressive.glb", "CesiumMan/CesiumMan.glb"])
def test_faint_offsets_are_stored_sparse(assets, tmp_path, monkeypatch, rel) -> None:
    character = load_gltf(assets / rel)
    clip = _edited_clip(character, "joint")
    alpha = _alpha(clip.n_frames)
    offsets, region = _region_offsets(character, np.random.default_rng(4), residue=0.9 * ZERO_OFFSET)
    n_moving = int(region.sum())
    blank = tmp_path / "blank.glb"  # the same export with drawings that change nothing
    export_stylized(character, blank, clip=clip, offsets=np.zeros_like(offsets), alpha=alpha, example_names=NAMES)
    out = tmp_path / "faint.glb"
    export_stylized(character, out, clip=clip, offsets=offsets, alpha=alpha, example_names=NAMES)
    growth = out.stat().st_size - blank.stat().st_size
    budget = 2 * n_moving * (12 + 4) + 2 * 1024 * len(character.mesh.parts)  # values + index, JSON per target
    print(f"{rel}: {n_moving} of {character.mesh.n_vertices} vertices move; the drawings cost {growth} B")
    assert growth <= budget
    # stored: exactly the region's offsets (float32), zero elsewhere
    back = load_gltf(out)
    stored = back.mesh.morph_positions[-2:]
    np.testing.assert_array_equal(stored[:, region], offsets[:, region].astype(np.float32))
    assert not np.any(stored[:, ~region])
    # what was left out: each vertex's residue, at most the tolerance in the mesh's own space
    size = float(np.ptp(character.mesh.positions, axis=0).max())
    left_out = np.where(region[None, :, None], 0.0, offsets)
    assert np.linalg.norm(left_out, axis=-1).max() <= ZERO_OFFSET * size
    # played: the offsets less that residue, at every frame (to float32 precision)
    _, got = _played(out)
    height = _height(character)
    assert np.abs(got - _reference_vertices(character, clip, offsets - left_out, alpha)).max() <= 1e-6 * height
    dense_err = np.abs(got - _reference_vertices(character, clip, offsets, alpha)).max() / height
    print(f"{rel}: played vs the exact offsets: {dense_err:.2e} x height (sum of weights <= {alpha.sum(1).max():.2f})")
    # negative control: with no tolerance the faint residue is stored, densely, and the budget is blown
    monkeypatch.setattr(gltf_export, "ZERO_OFFSET", 0.0)
    dense = tmp_path / "dense.glb"
    export_stylized(character, dense, clip=clip, offsets=offsets, alpha=alpha, example_names=NAMES)
    assert dense.stat().st_size - blank.stat().st_size > budget


def test_sparse_is_chosen_only_when_smaller(assets, tmp_path) -> None:
    """A target moving most vertices stays dense; one moving a few is sparse (sizes worked out here)."""
    character = load_gltf(assets / "CesiumMan" / "CesiumMan.glb")
    clip = character.clip(0, 24.0)
    V = character.mesh.n_vertices
    offsets = np.zeros((2, V, 3))
    offsets[0, : int(0.9 * V)] = 0.01  # 90 %: 14 bytes a vertex sparse > 12 dense
    offsets[1, : int(0.1 * V)] = 0.01  # 10 %: sparse
    out = tmp_path / "s.glb"
    export_stylized(character, out, clip=clip, offsets=offsets, alpha=_alpha(clip.n_frames), example_names=NAMES)
    gl, _ = _raw_json(out)
    acc = [gl["accessors"][t["POSITION"]] for t in gl["meshes"][0]["primitives"][0]["targets"][-2:]]
    assert "sparse" not in acc[0] and gl["bufferViews"][acc[0]["bufferView"]]["byteLength"] == 12 * V
    assert acc[1]["sparse"]["count"] == int(0.1 * V) and "bufferView" not in acc[1]


# --------------------------------------------------------------------------------------------------
# 3. nothing left unused
# --------------------------------------------------------------------------------------------------

_VALIDATE_JS = """
const fs = require('fs');
const validator = require('gltf-validator');
const data = new Uint8Array(fs.readFileSync(process.argv[2]));
validator.validateBytes(data, {maxIssues: 0}).then(r => process.stdout.write(JSON.stringify(r)))
  .catch(e => { process.stderr.write(String(e)); process.exit(2); });
"""


@pytest.fixture(scope="module")
def validate(tmp_path_factory):
    """``validate(path) -> Counter`` of the Khronos glTF validator's message codes; skips without it."""
    node, npm = shutil.which("node"), shutil.which("npm")
    if node is None or npm is None:
        pytest.skip("node/npm are not installed: the Khronos glTF validator runs on node")
    root = subprocess.run([npm, "root", "-g"], capture_output=True, text=True, timeout=60).stdout.strip()
    env = {"NODE_PATH": root, "PATH": str(Path(node).parent)}
    found = subprocess.run([node, "-e", "require.resolve('gltf-validator')"], env=env, capture_output=True, timeout=60)
    if found.returncode != 0:
        pytest.skip("the npm package gltf-validator is not installed (npm install -g gltf-validator)")
    script = tmp_path_factory.mktemp("validator") / "validate.js"
    script.write_text(_VALIDATE_JS)

    def run(path: Path, severity: int = 3) -> Counter:
        """Message codes of at most ``severity`` (0 errors, 1 warnings, 2 infos, 3 hints)."""
        done = subprocess.run([node, str(script), str(path)], env=env, capture_output=True, text=True, timeout=120)
        assert done.returncode == 0, done.stderr
        report = json.loads(done.stdout)
        assert report["info"]["version"] == "2.0", report["issues"]  # it read the file as glTF
        return Counter(m["code"] for m in report["issues"]["messages"] if m["severity"] <= severity)

    return run


def _new_issues(validate, source: Path, out: Path) -> dict[str, int]:
    before, after = validate(source), validate(out)
    return {code: n - before[code] for code, n in after.items() if n > before[code]}


@pytest.mark.parametrize("name", list(CASES))
def test_validator_finds_nothing_new(assets, tmp_path, validate, name) -> None:
    rel, _, edit = CASES[name]
    character = load_gltf(assets / rel)
    clip = _edited_clip(character, edit)
    out = tmp_path / "stylized.glb"
    offsets, _ = _region_offsets(character, np.random.default_rng(0), residue=0.1 * ZERO_OFFSET)
    export_stylized(character, out, clip=clip, offsets=offsets, alpha=_alpha(clip.n_frames), example_names=NAMES)
    assert _new_issues(validate, assets / rel, out) == {}


def test_replaced_weight_outputs_are_removed(assets, tmp_path, validate, monkeypatch) -> None:
    """RobotExpressive animates its face targets in 14 clips; each output is rewritten, none left behind."""
    source = assets / "RobotExpressive" / "RobotExpressive.glb"
    character = load_gltf(source)
    clip = character.clip(0, 24.0)
    args = {"clip": clip, "offsets": _offsets(character, np.random.default_rng(0)), "alpha": _alpha(clip.n_frames)}
    out = tmp_path / "stylized.glb"
    export_stylized(character, out, **args, example_names=NAMES)
    gl, blob = _raw_json(out)
    src, _ = _raw_json(source)
    n_weights = sum(ch["target"]["path"] == "weights" for a in src["animations"] for ch in a["channels"])
    assert n_weights == 14
    # counted here: every accessor is referenced by something, every view by an accessor or image
    refs = Counter()
    for mesh in gl["meshes"]:
        for p in mesh["primitives"]:
            refs.update(
                [*p["attributes"].values(), p.get("indices"), *(v for t in p.get("targets", []) for v in t.values())]
            )
    refs.update(s.get("inverseBindMatrices") for s in gl["skins"])
    refs.update(x for a in gl["animations"] for s in a["samplers"] for x in (s["input"], s["output"]))
    assert set(range(len(gl["accessors"]))) <= set(refs)
    views = {a["bufferView"] for a in gl["accessors"] if "bufferView" in a}
    views |= {a["sparse"][k]["bufferView"] for a in gl["accessors"] if "sparse" in a for k in ("indices", "values")}
    views |= {i["bufferView"] for i in gl.get("images", [])}
    assert views == set(range(len(gl["bufferViews"])))
    assert len(blob) - sum(v["byteLength"] for v in gl["bufferViews"]) < 4 * len(gl["bufferViews"])  # no dead bytes
    assert validate(out)["UNUSED_OBJECT"] == validate(source)["UNUSED_OBJECT"]
    # negative control: without the tidy-up, the 14 old outputs stay and the validator says so
    monkeypatch.setattr(gltf_tidy, "tidy_safe", lambda gl: False)
    untidy = tmp_path / "untidy.glb"
    export_stylized(character, untidy, **args, example_names=NAMES)
    assert _new_issues(validate, source, untidy) == {"UNUSED_OBJECT": 14}


def test_drop_unused_renumbers_references() -> None:
    """A hand-made document: only the unreferenced candidate and its own view go; indices shift down."""
    gl = {
        "bufferViews": [{"buffer": 0, "byteOffset": o, "byteLength": 8} for o in (0, 8, 16)],
        "accessors": [
            {"bufferView": 0, "count": 2},
            {"bufferView": 1, "count": 2},  # candidate, unreferenced, alone on view 1
            {"bufferView": 2, "count": 2},  # candidate, still referenced
            {"bufferView": 2, "byteOffset": 4, "count": 1},
        ],
        "animations": [{"samplers": [{"input": 0, "output": 2}, {"input": 0, "output": 3}]}],
        "images": [{"bufferView": 2}],
    }
    assert gltf_tidy.drop_unused(gl, {1, 2}) == (1, 1)
    assert [a.get("byteOffset", 0) for a in gl["accessors"]] == [0, 0, 4]
    assert gl["animations"][0]["samplers"] == [{"input": 0, "output": 1}, {"input": 0, "output": 2}]
    assert [a["bufferView"] for a in gl["accessors"]] == [0, 1, 1] and gl["images"] == [{"bufferView": 1}]
    blob = bytes(range(24))
    assert gltf_tidy.compact_blob(gl, blob) == bytes(range(8)) + bytes(range(16, 24))
    assert [v["byteOffset"] for v in gl["bufferViews"]] == [0, 8]


# --------------------------------------------------------------------------------------------------
# 4. unchanged channels keep their keys
# --------------------------------------------------------------------------------------------------


def _stylized_channels(gl: dict) -> dict[tuple[int, str], dict]:
    anim = next(a for a in gl["animations"] if a["name"] == "stylized")
    return {(c["target"]["node"], c["target"]["path"]): anim["samplers"][c["sampler"]] for c in anim["channels"]}


def test_unchanged_channels_share_the_source_keys(assets, tmp_path) -> None:
    """RecursiveSkeletons: 840 rotation channels, one edited; the other 839 reuse the source's data."""
    source = assets / "RecursiveSkeletons" / "RecursiveSkeletons.glb"
    character = load_gltf(source)
    clip = _edited_clip(character, "joint")
    edited = int(
        character.skeleton.source_index[character.skeleton.joint_indices[len(character.skeleton.joint_indices) // 2]]
    )
    out = tmp_path / "stylized.glb"
    export_stylized(
        character,
        out,
        clip=clip,
        offsets=np.zeros((2, character.mesh.n_vertices, 3)),
        alpha=_alpha(clip.n_frames),
        example_names=NAMES,
    )
    gl, _ = _raw_json(out)
    track = gl["animations"][0]
    src_out = {(c["target"]["node"], c["target"]["path"]): track["samplers"][c["sampler"]] for c in track["channels"]}
    mine = _stylized_channels(gl)
    shared = [k for k, s in src_out.items() if mine[k]["output"] == s["output"] and mine[k]["input"] == s["input"]]
    assert len(src_out) == 840 and sorted(set(src_out) - set(shared)) == [(edited, "rotation")]
    assert gl["accessors"][mine[(edited, "rotation")]["input"]]["count"] == clip.n_frames
    assert out.stat().st_size < 1.5 * source.stat().st_size  # it was 2.9x with every channel sampled at every frame


def test_unchanged_channels_play_the_source_between_frames(assets, tmp_path) -> None:
    """Fox's Walk, a shot of frames 5..30 (starting after 0): untouched joints follow the source's keys."""
    fox = load_gltf(assets / "Fox" / "Fox.glb")
    walk = fox.clip("Walk", 24.0)
    shot = walk.frames(slice(5, 31))
    sk = fox.skeleton
    node = int(sk.joint_indices[len(sk.joint_indices) // 2])
    rot = shot.rotation.copy()
    rot[:, node] = rot[::-1, node]  # a visible edit on one joint
    shot = dataclasses.replace(shot, rotation=rot)
    out = tmp_path / "stylized.glb"
    zeros = np.zeros((2, fox.mesh.n_vertices, 3))
    export_stylized(fox, out, clip=shot, offsets=zeros, alpha=_alpha(shot.n_frames), example_names=NAMES)
    back = load_gltf(out)
    anim = back.animation("stylized")
    assert max(c.times[-1] for c in anim.channels) == pytest.approx((shot.n_frames - 1) / 24.0, abs=1e-6)
    # at the frames and between them (quarter frames), against the source clip from the shot's start
    tau = np.arange(4 * (shot.n_frames - 1) + 1) / 96.0
    got = sample_animation(anim, back.skeleton, 24.0, back.mesh.morph_default, times=tau)
    src = sample_animation(fox.animation("Walk"), sk, 24.0, fox.mesh.morph_default, times=shot.start_time + tau)
    others = np.setdiff1d(np.arange(sk.n_nodes), [node])
    dots = np.abs(np.sum(got.rotation[:, others] * src.rotation[:, others], axis=-1))
    assert np.all(dots >= 1 - 1e-6)
    np.testing.assert_allclose(got.translation[:, others], src.translation[:, others], atol=1e-5 * _height(fox))
    # the edited joint plays the edit at every frame
    frames = sample_animation(anim, back.skeleton, 24.0, back.mesh.morph_default, times=tau[::4])
    np.testing.assert_allclose(np.abs(np.sum(frames.rotation[:, node] * rot[:, node], axis=-1)), 1.0, atol=1e-6)
    gl, _ = _raw_json(out)
    walk_json = next(a for a in gl["animations"] if a["name"] == "Walk")
    n_src = gl["accessors"][walk_json["samplers"][0]["input"]]["count"]
    counts = [gl["accessors"][s["input"]]["count"] for s in _stylized_channels(gl).values()]
    assert max(counts) == shot.n_frames and min(counts) < n_src  # windowed copies are shorter than the source


def test_character_without_source_stores_faint_offsets_sparse(assets, tmp_path, validate) -> None:
    """A BVH body is written from scratch: its drawings are sparse too, and the file is valid glTF."""
    from drawover.io.bvh import load_bvh

    character = load_bvh(assets / "bvh_cmu_jumping_jacks" / "jumping_jacks.bvh")
    clip = _edited_clip(character, "joint").frames(slice(0, 40))
    offsets, region = _region_offsets(character, np.random.default_rng(6), residue=0.5 * ZERO_OFFSET)
    out = tmp_path / "bvh.glb"
    export_stylized(character, out, clip=clip, offsets=offsets, alpha=_alpha(clip.n_frames), example_names=NAMES)
    gl, _ = _raw_json(out)
    accessors = [gl["accessors"][t["POSITION"]] for t in gl["meshes"][0]["primitives"][0]["targets"][-2:]]
    assert [a["sparse"]["count"] for a in accessors] == [int(region.sum())] * 2
    back = load_gltf(out)
    np.testing.assert_array_equal(
        back.mesh.morph_positions[-2:], np.where(region[:, None], offsets, 0).astype(np.float32)
    )
    assert validate(out, severity=0) == {}
    assert validate(out)["UNUSED_OBJECT"] == 0


def test_kept_keys_on_a_hand_made_channel() -> None:
    """Keys at 0, 0.5, 1, 1.5, 2 s; a clip of frames at 0.25 .. 1.75 s (4 fps): truths worked out by hand."""
    times = np.arange(5) * 0.5
    vals = np.stack([times, -times, times**2], axis=1)
    t = 0.25 + np.arange(7) / 4.0
    clip = Clip("c", 4.0, 0.25, np.zeros((7, 1, 4)), np.zeros((7, 1, 3)), np.ones((7, 1, 3)), np.zeros((7, 0)))
    linear = Channel(0, "translation", "LINEAR", times, vals)
    played = np.stack([t, -t, np.interp(t, times, times**2)], axis=1)
    key_t, key_v, shared = kept_keys(linear, clip, played)
    assert not shared
    np.testing.assert_allclose(key_t, [0.0, 0.25, 0.75, 1.25, 1.5])  # the ends, then the keys inside, from 0
    np.testing.assert_allclose(key_v[1:-1], vals[1:4])
    np.testing.assert_allclose(key_v[[0, -1]], played[[0, -1]])
    edited = played.copy()
    edited[3, 0] += 1e-3
    assert kept_keys(linear, clip, edited) is None  # the edit changed it: every frame instead
    step = Channel(0, "translation", "STEP", times, vals)
    key_t, key_v, _ = kept_keys(step, clip, vals[np.searchsorted(times, t, side="right") - 1])
    np.testing.assert_allclose(key_v[0], vals[0])  # held from the key before 0.25 s
    np.testing.assert_allclose(key_v[-1], vals[3])  # and before 1.75 s
    cubic = Channel(
        0, "translation", "CUBICSPLINE", times, np.stack([np.zeros_like(vals), vals, np.zeros_like(vals)], 1)
    )
    assert kept_keys(cubic, clip, evaluate_channel(cubic, t)) is None  # a cut spline: every frame
    whole = dataclasses.replace(
        clip,
        start_time=0.0,
        rotation=np.zeros((9, 1, 4)),
        translation=np.zeros((9, 1, 3)),
        scale=np.ones((9, 1, 3)),
        morph_weights=np.zeros((9, 0)),
    )
    key_t, key_v, shared = kept_keys(cubic, whole, evaluate_channel(cubic, np.arange(9) / 4.0))
    assert shared and key_t is times and key_v is cubic.values  # all its keys: referenced as they are
