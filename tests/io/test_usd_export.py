"""export_usd: UsdSkel itself, baking the exported stage, reproduces drawover's evaluation of the glTF.

The truth for the real assets is drawover's reader and skinning applied to the ``stylized.glb`` (morph
weights and the drawings' offsets included); the USD side is ``UsdSkel.BakeSkinning`` run by usd-core on a
copy of the written stage, so every convention (row-vector matrices, bind vs rest transforms, quaternion
order, blend shapes before skinning, V flip aside) is checked by USD's own code. An analytic two-joint case
checks the same path against numbers written by hand, and USD's validators must report no error.
"""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import numpy as np
import pytest

from drawover.io.gltf_export import export_stylized
from drawover.io.gltf_read import load_gltf
from drawover.io.gltf_write import write_glb
from drawover.io.usd_export import export_usd, write_usd
from drawover.rig.animation import Animation, Channel
from drawover.rig.character import Character, Part, SkinnedMesh
from drawover.rig.skeleton import Skeleton
from drawover.rig.skinning import pose_clip

pxr = pytest.importorskip("pxr", reason="usd-core is not installed (pip install 'drawover[usd]')")
from pxr import Gf, Tf, Usd, UsdGeom, UsdSkel, UsdValidation  # noqa: E402

NAMES = ["drawing_f012", "drawing_f030"]
CASES = {  # name: (asset, its own clip to rebind and bake)
    "CesiumMan": ("CesiumMan/CesiumMan.glb", "animation0"),  # its walk starts at 1/24 s: time code 1
    "RobotExpressive": ("RobotExpressive/RobotExpressive.glb", "Wave"),
    "Fox": ("Fox/Fox.glb", "Run"),
    # animated joints with a 0.3 scale, which SkelAnimation's 16-bit scales cannot hold (JointTable.split)
    "RecursiveSkeletons": ("RecursiveSkeletons/RecursiveSkeletons.glb", "Track0"),
}


def _baked(usd_path: Path, tmp: Path, clip: str | None = None) -> tuple[Usd.Stage, list[UsdGeom.Mesh]]:
    """Bake UsdSkel skinning on a copy of the file (rebound to ``clip`` first); the stage and its meshes."""
    copy = tmp / f"baked_{Tf.MakeValidIdentifier(clip or 'bound')}{usd_path.suffix}"
    shutil.copyfile(usd_path, copy)
    stage = Usd.Stage.Open(str(copy))
    root = UsdSkel.Root(stage.GetDefaultPrim())
    if clip is not None:
        skel = next(p for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton))
        anim = root.GetPath().AppendChild("Animations").AppendChild(Tf.MakeValidIdentifier(clip))
        UsdSkel.BindingAPI(skel).GetAnimationSourceRel().SetTargets([anim])
        assert stage.GetPrimAtPath(anim).IsA(UsdSkel.Animation)
    assert UsdSkel.BakeSkinning(root, Gf.Interval(-1e6, 1e6))
    meshes = [UsdGeom.Mesh(p) for p in stage.GetPrimAtPath(root.GetPath().AppendChild("Meshes")).GetChildren()]
    return stage, meshes


def _world_points(meshes: list[UsdGeom.Mesh], code: float) -> np.ndarray:
    """World-space points of all meshes at ``code``, concatenated in authored order. ``(V, 3)``."""
    out = []
    for m in meshes:
        p = np.asarray(m.GetPointsAttr().Get(code), dtype=np.float64)
        X = np.asarray(m.ComputeLocalToWorldTransform(code), dtype=np.float64)  # row-vector convention
        out.append(p @ X[:3, :3] + X[3, :3])
    return np.concatenate(out)


def _errors(stage_path: Path) -> list[str]:
    """Error-level findings of every registered UsdValidation validator (what usdchecker runs)."""
    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    stage = Usd.Stage.Open(str(stage_path))
    errors = UsdValidation.ValidationContext(validators).Validate(stage)
    return [e.GetErrorAsString() for e in errors if e.GetType() == UsdValidation.ValidationErrorType.Error]


def _height(character) -> float:
    return float(np.ptp(pose_clip(character, character.clip(0, 24.0), frames=slice(0, 1))[0], axis=0).max())


# --------------------------------------------------------------------------------------------------
# Real characters, stylized
# --------------------------------------------------------------------------------------------------


@dataclasses.dataclass
class Exported:
    name: str
    glb: Path
    usd: Path
    other: str


@pytest.fixture(scope="module", params=list(CASES))
def exported(request, assets, tmp_path_factory) -> Exported:
    rel, other = CASES[request.param]
    character = load_gltf(assets / rel)
    clip = character.clip(0, 24.0)
    p = character.mesh.positions
    size = float(np.ptp(p, axis=0).max())
    rng = np.random.default_rng(3)
    offsets = np.stack([0.03 * size * np.sin(p @ rng.normal(size=(3, 3)) * 2.0 / size) for _ in NAMES])
    offsets[1, np.arange(len(p)) % 4 != 0] = 0.0  # the second drawing moves a vertex in four: sparse blend shapes
    s = np.linspace(0.0, 1.0, clip.n_frames)
    alpha = np.stack([s, np.clip(1 - np.abs(s - 0.6) / 0.3, 0, 1)], axis=1)
    folder = tmp_path_factory.mktemp(request.param)
    glb = folder / "stylized.glb"
    export_stylized(character, glb, clip=clip, offsets=offsets, alpha=alpha, example_names=NAMES)
    usd = folder / "stylized.usdc"
    res = export_usd(glb, usd)
    assert res.bound_clip == "stylized" and res.fps == 24.0
    return Exported(request.param, glb, usd, other)


def test_baked_skinning_matches_drawover_at_every_frame(exported: Exported, tmp_path: Path) -> None:
    back = load_gltf(exported.glb)
    clip = back.clip("stylized", 24.0)
    truth = pose_clip(back, clip)
    assert np.abs(back.mesh.morph_positions).max() > 0  # the drawings are there to be checked
    stage, meshes = _baked(exported.usd, tmp_path)
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (0.0, clip.n_frames - 1)
    err = max(np.abs(_world_points(meshes, k) - truth[k]).max() for k in range(clip.n_frames))
    err /= _height(back)
    print(f"{exported.name}: stylized clip, max error {err:.2e} x height over {clip.n_frames} frames")
    assert err <= 1e-5
    # negative control: the drawings' weights matter (the rest-weight pose differs from the truth)
    no_drawings = dataclasses.replace(clip, morph_weights=np.zeros_like(clip.morph_weights))
    assert np.abs(pose_clip(back, no_drawings)[-1] - truth[-1]).max() / _height(back) > 1e-3


def test_other_clips_play_when_rebound(exported: Exported, tmp_path: Path) -> None:
    back = load_gltf(exported.glb)
    clip = back.clip(exported.other, 24.0)
    truth = pose_clip(back, clip)
    stage, meshes = _baked(exported.usd, tmp_path, exported.other)
    codes = clip.times * 24.0
    err = max(np.abs(_world_points(meshes, c) - truth[k]).max() for k, c in enumerate(np.round(codes, 3)))
    err /= _height(back)
    print(f"{exported.name}: clip {exported.other}, max error {err:.2e} x height over {clip.n_frames} frames")
    assert err <= 1e-5


def test_the_stage_passes_usd_validation(exported: Exported) -> None:
    assert _errors(exported.usd) == []
    stage = Usd.Stage.Open(str(exported.usd))
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y and UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    shapes = [p for p in stage.Traverse() if p.IsA(UsdSkel.BlendShape)]
    names = {p.GetName() for p in shapes}
    assert set(NAMES) <= names
    sparse = [p for p in shapes if p.GetName() == NAMES[1]]
    assert sparse and all(UsdSkel.BlendShape(p).GetPointIndicesAttr().HasAuthoredValue() for p in sparse)
    if exported.name == "RecursiveSkeletons":  # the 0.3 scales went to motionless joints (JointTable.split)
        skel = next(p for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton))
        assert any(str(j).endswith("_scale") for j in UsdSkel.Skeleton(skel).GetJointsAttr().Get())


def test_validation_finds_a_broken_binding(exported: Exported, tmp_path: Path) -> None:
    """Negative control: the validators run and see skel data on a prim without SkelBindingAPI."""
    broken = tmp_path / "broken.usda"
    stage = Usd.Stage.Open(str(exported.usd))
    mesh = next(p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh))
    mesh.RemoveAPI(UsdSkel.BindingAPI)
    stage.Export(str(broken))
    assert _errors(broken)


# --------------------------------------------------------------------------------------------------
# Analytic case: two joints, a known rotation
# --------------------------------------------------------------------------------------------------


def _rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def _rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def _two_joint_character() -> Character:
    """Root at (0.5, 0, 0) turned 30 deg about X; child 1 m up its Y; the child turns 0..90 deg about Z."""
    skel = Skeleton(
        names=("root", "tip", "body"),
        parents=np.array([-1, 0, -1]),
        rest_translation=np.array([[0.5, 0, 0], [0, 1, 0], [0, 0, 0]], dtype=np.float64),
        rest_rotation=np.array([[np.sin(np.pi / 12), 0, 0, np.cos(np.pi / 12)], [0, 0, 0, 1], [0, 0, 0, 1]]),
        rest_scale=np.ones((3, 3)),
        is_joint=np.array([True, True, False]),
        source_index=np.arange(3),
    )
    R0 = _rot_x(np.pi / 6)
    G = np.tile(np.eye(4), (2, 1, 1))  # rest world transforms of root and tip (the bind pose)
    G[0, :3, :3], G[0, :3, 3] = R0, [0.5, 0, 0]
    G[1, :3, :3], G[1, :3, 3] = R0, R0 @ [0, 1, 0] + [0.5, 0, 0]
    tip = G[1, :3, 3]
    positions = np.array([G[0, :3, 3], tip + [0.3, 0, 0], tip + [0, 0, 0.3], tip + R0 @ [0, 0.5, 0]])
    mesh = SkinnedMesh(
        positions=positions,
        normals=None,
        faces=np.array([[0, 1, 2], [1, 3, 2]]),
        uv=None,
        colors=np.ones((4, 4)),
        bone_index=np.array([[0, 1], [1, 0], [1, 0], [0, 1]]),
        bone_weight=np.array([[1.0, 0], [1, 0], [1, 0], [0.5, 0.5]]),
        bone_node=np.array([0, 1]),
        inverse_bind=np.linalg.inv(G),
        morph_positions=np.zeros((0, 4, 3)),
        morph_names=(),
        morph_default=np.zeros(0),
        morph_node=np.zeros(0, dtype=np.int64),
        parts=(Part("body", 0, 0, 2, 0, 4, 0, 2, "", True),),
    )
    times = np.arange(5) / 24.0
    turn = np.linspace(0, np.pi / 2, 5)
    q = np.stack([np.zeros(5), np.zeros(5), np.sin(turn / 2), np.cos(turn / 2)], axis=1)
    anim = Animation("bend", (Channel(1, "rotation", "LINEAR", times, q),))
    return Character("two_joints", None, skel, mesh, (anim,))


def test_two_joint_analytic_rotation(tmp_path: Path) -> None:
    glb = tmp_path / "two.glb"
    write_glb(_two_joint_character(), glb)
    usd = tmp_path / "two.usda"
    export_usd(glb, usd)
    _, meshes = _baked(usd, tmp_path)
    R0 = _rot_x(np.pi / 6)
    base, tip = np.array([0.5, 0, 0]), np.array([0.5, 0, 0]) + R0 @ [0, 1, 0]
    for k, a in enumerate(np.linspace(0, np.pi / 2, 5)):
        R = R0 @ _rot_z(a) @ R0.T  # the tip's turn about its own (rotated) Z, seen in world space
        moved = [base, tip + R @ [0.3, 0, 0], tip + R @ [0, 0, 0.3]]
        mid = tip + R0 @ [0, 0.5, 0]
        moved.append(0.5 * mid + 0.5 * (tip + R @ (mid - tip)))  # half root (still), half tip
        np.testing.assert_allclose(_world_points(meshes, float(k)), np.array(moved), atol=1e-6)
    assert _errors(usd) == []


def test_a_joint_bound_by_two_skins_keeps_both_bind_matrices(tmp_path: Path) -> None:
    """Two bones on one node with different inverse bind matrices (two glTF skins): an extra bind joint."""
    c = _two_joint_character()
    m = c.mesh
    shift = np.eye(4)
    shift[:3, 3] = [0.0, 0.2, -0.1]
    mesh = dataclasses.replace(
        m,
        bone_node=np.array([0, 1, 1]),
        inverse_bind=np.concatenate([m.inverse_bind, (m.inverse_bind[1] @ shift)[None]]),
        bone_index=np.array([[0, 1], [1, 0], [2, 0], [0, 2]]),
    )
    c = dataclasses.replace(c, mesh=mesh)
    usd = tmp_path / "two_skins.usda"
    write_usd(c, usd)
    _, meshes = _baked(usd, tmp_path)
    truth = pose_clip(c, c.clip(0, 24.0))
    assert not np.allclose(truth[-1, 2], pose_clip(dataclasses.replace(c, mesh=m), c.clip(0, 24.0))[-1, 2])
    for k in range(len(truth)):
        np.testing.assert_allclose(_world_points(meshes, float(k)), truth[k], atol=1e-6)
    stage = Usd.Stage.Open(str(usd))
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath("/two_joints/Skeleton"))
    assert [str(j) for j in skel.GetJointsAttr().Get()][-1] == "root/tip/tip_bind"
    assert _errors(usd) == []


def test_a_file_stylized_twice_binds_the_newest_clip(assets, tmp_path: Path) -> None:
    path = assets / "CesiumMan" / "CesiumMan.glb"
    for name in ("once", "twice"):  # export_stylized names the second new clip stylized_2
        c = load_gltf(path)
        clip = c.clip(0 if name == "once" else "stylized", 24.0)
        offsets = np.zeros((1, c.mesh.n_vertices, 3))
        offsets[0, :, 1] = 0.01
        path = tmp_path / f"{name}.glb"
        export_stylized(c, path, clip=clip, offsets=offsets, alpha=np.ones((clip.n_frames, 1)), example_names=[name])
    res = export_usd(path, tmp_path / "twice.usdc")
    assert res.clips[-2:] == ("stylized", "stylized_2") and res.bound_clip == "stylized_2"
    assert export_usd(path, tmp_path / "first.usdc", bind_clip="stylized").bound_clip == "stylized"
