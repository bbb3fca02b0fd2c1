"""Propagation + baking of every frame: ``stylized_vertices`` vs plain numpy, vs the memory bandwidth.

A synthetic rig (seeded): a 60-joint tree, 50,000 vertices with 4 influences each (weights on a joint and
its neighbours in the tree), one example (a bind-space offset and its ease curve alpha(t)), and a 1,000-frame
clip with random smooth joint rotations. The output is the stylized world vertices of every frame,
``(1000, 50000, 3)`` float64 = 1.2 GB, written chunk by chunk (``CHUNK`` frames at a time) into one
preallocated array.

* ours: :func:`drawover.stylize.pipeline.stylized_vertices` per chunk (FK, skinning matrices, per-vertex
  blend over the 4 influences, morph + offsets, apply), written in place (``out=``).
* plain numpy: FK (drawover's), then ``einsum`` on *dense* (V, J) weights (BLAS matmul) for the blended
  matrices, then ``einsum`` to apply them to ``v_hat + alpha(t) d``.
* bandwidth: ``np.copyto`` of an array of the output's size into another, in the same chunks. The fraction
  reported is ``t_copy / t_ours``: how close producing the output comes to just copying that many bytes.
"""

from __future__ import annotations

import gc

import numpy as np

from benchmarks._util import Row, spread, time_once
from drawover.rig.character import Character, SkinnedMesh
from drawover.rig.clip import Clip
from drawover.rig.fk import forward_kinematics
from drawover.rig.skeleton import Skeleton
from drawover.stylize.pipeline import StylizeResult, stylized_vertices

SECTION = "3. propagation + baking"
CHUNK = 50


def synthetic_rig(n_vertices: int, n_joints: int, n_frames: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    parents = np.array([-1] + [int(rng.integers(max(0, i - 4), i)) for i in range(1, n_joints)])
    rest_t = rng.normal(0, 0.15, (n_joints, 3))
    rest_t[0] = 0
    ident_q = np.tile([0.0, 0.0, 0.0, 1.0], (n_joints, 1))
    skel = Skeleton(
        names=tuple(f"j{i}" for i in range(n_joints)),
        parents=parents,
        rest_translation=rest_t,
        rest_rotation=ident_q,
        rest_scale=np.ones((n_joints, 3)),
        is_joint=np.ones(n_joints, bool),
        source_index=np.arange(n_joints),
    )
    G0 = forward_kinematics(skel, _clip(skel, np.zeros((1, n_joints, 3)), 1))[0]
    home = rng.integers(0, n_joints, n_vertices)
    pos = G0[home, :3, 3] + rng.normal(0, 0.05, (n_vertices, 3))
    idx = np.stack(
        [
            home,
            np.maximum(parents[home], 0),
            rng.integers(0, n_joints, n_vertices),
            rng.integers(0, n_joints, n_vertices),
        ],
        1,
    )
    w = rng.uniform(0.05, 1.0, (n_vertices, 4)) * [4.0, 2.0, 1.0, 0.5]
    w /= w.sum(1, keepdims=True)
    mesh = SkinnedMesh(
        positions=pos,
        normals=None,
        faces=np.zeros((0, 3), np.int64),
        uv=None,
        colors=np.ones((n_vertices, 4)),
        bone_index=idx.astype(np.int64),
        bone_weight=w,
        bone_node=np.arange(n_joints),
        inverse_bind=np.linalg.inv(G0),
        morph_positions=np.zeros((0, n_vertices, 3)),
        morph_names=(),
        morph_default=np.zeros(0),
        morph_node=np.zeros(0, np.int64),
        parts=(),
    )
    character = Character(name="synthetic", source=None, skeleton=skel, mesh=mesh, animations=())
    t = np.arange(n_frames)[:, None, None]
    freq = rng.uniform(0.01, 0.08, (1, n_joints, 3))
    rotvec = 0.4 * np.sin(freq * t + rng.uniform(0, 6.3, (1, n_joints, 3)))
    clip = _clip(skel, rotvec, n_frames)
    offsets = rng.normal(0, 0.01, (1, n_vertices, 3))
    te = n_frames // 2
    s = np.clip(1 - np.abs(np.arange(n_frames) - te) / (0.4 * n_frames), 0, 1)
    alpha = (3 * s**2 - 2 * s**3)[:, None]
    result = StylizeResult(
        clip=clip, original=clip, camera=None, offsets=offsets, alpha=alpha, frames=np.arange(n_frames), reports=()
    )
    return character, result


def _clip(skel, rotvec, n_frames) -> Clip:
    from scipy.spatial.transform import Rotation

    J = skel.n_nodes
    q = Rotation.from_rotvec(rotvec.reshape(-1, 3)).as_quat().reshape(n_frames, J, 4)
    return Clip(
        name="synthetic",
        fps=24.0,
        start_time=0.0,
        rotation=q,
        translation=np.broadcast_to(skel.rest_translation, (n_frames, J, 3)).copy(),
        scale=np.ones((n_frames, J, 3)),
        morph_weights=np.zeros((n_frames, 0)),
    )


def numpy_bake(character, result, frames, W_dense):
    mesh = character.mesh
    sub = result.clip.frames(frames)
    G = forward_kinematics(character.skeleton, sub)
    M = np.matmul(G[:, mesh.bone_node], mesh.inverse_bind)[:, :, :3, :]
    S = np.einsum("vb,tbij->tvij", W_dense, M, optimize=True)
    bind = mesh.positions[None] + np.einsum("tk,kvc->tvc", result.alpha[frames], result.offsets)
    return np.einsum("tvij,tvj->tvi", S[..., :3], bind) + S[..., 3]


def run(quick: bool) -> list[Row]:
    V, J, T = (5_000, 20, 100) if quick else (50_000, 60, 1_000)
    repeats = 3
    character, result = synthetic_rig(V, J, T)
    W_dense = character.mesh.dense_weights()
    out = np.zeros((T, V, 3))
    out.fill(1.0)  # touched before timing: whichever ran first would otherwise pay for mapping 1.2 GB
    src = np.random.default_rng(1).random((T, V, 3))
    chunks = [np.arange(a, min(a + CHUNK, T)) for a in range(0, T, CHUNK)]

    def ours():
        for fr in chunks:
            stylized_vertices(character, result, fr, out=out[fr[0] : fr[-1] + 1])

    def plain():
        for fr in chunks:
            out[fr[0] : fr[-1] + 1] = numpy_bake(character, result, fr, W_dense)

    def copy():
        for fr in chunks:
            np.copyto(out[fr[0] : fr[-1] + 1], src[fr[0] : fr[-1] + 1])

    # both must give the same vertices
    check = stylized_vertices(character, result, chunks[0])
    err = float(np.max(np.abs(check - numpy_bake(character, result, chunks[0], W_dense))))
    label = f"{V:,} vertices, {J} joints, {T:,} frames"
    # warm up on one chunk, then each repeat runs all three in a rotating order (side by side)
    stylized_vertices(character, result, chunks[0])
    numpy_bake(character, result, chunks[0], W_dense)
    fns = [ours, plain, copy]
    times = [[], [], []]
    for i in range(repeats):
        for k in np.roll(np.arange(3), i):
            gc.collect()
            times[k].append(time_once(fns[k]))
    a, b, c = (np.array(t) for t in times)
    r, a2, r2 = a / b, a, a / c
    nbytes = out.nbytes
    rows = [
        Row(
            section=SECTION,
            name=f"stylized_vertices vs plain numpy einsum ({label})",
            unit="ms",
            value=float(np.median(a)),
            value_spread=spread(a),
            peer_name="numpy einsum (dense weights, BLAS)",
            peer=float(np.median(b)),
            peer_spread=spread(b),
            ratio=float(np.median(r)),
            ratio_spread=spread(r),
            n=repeats,
            notes=f"chunks of {CHUNK} frames; max |ours - numpy| = {err:.1e}",
            extra={"max_abs_diff": err},
        ),
        Row(
            section=SECTION,
            name=f"stylized_vertices vs copying the output's bytes ({nbytes / 1e9:.2f} GB)",
            unit="ms",
            value=float(np.median(a2)),
            value_spread=spread(a2),
            peer_name="np.copyto, same size",
            peer=float(np.median(c)),
            peer_spread=spread(c),
            ratio=float(np.median(r2)),
            ratio_spread=spread(r2),
            n=repeats,
            target=">= 50% of memory bandwidth (copy time / our time >= 0.5)",
            extra={
                "output_bytes": nbytes,
                "copy_GBps_read_plus_write": 2 * nbytes / (np.median(c) / 1e3) / 1e9,
                "ours_output_GBps": nbytes / (np.median(a2) / 1e3) / 1e9,
                "fraction_of_bandwidth": float(np.median(1.0 / r2)),
            },
        ),
    ]
    frac = float(np.median(1.0 / r2))
    rows[1].met = frac >= 0.5
    rows[1].notes = (
        f"fraction of bandwidth = copy/ours = {100 * frac:.1f}%; copy moves "
        f"{rows[1].extra['copy_GBps_read_plus_write']:.1f} GB/s (read+write), ours writes "
        f"{rows[1].extra['ours_output_GBps']:.2f} GB/s of output"
    )
    return rows
