"""Retargeting quality on every motion x character pair: ``python benchmarks/bench_retarget.py [--fps N]``.

For each of the 6 BVH captures in ``../shared/assets`` onto each of the 5 humanoid glTF characters, the
motion is retargeted at its own frame rate (``--fps`` resamples) with the automatic joint map, and measured
from the world positions of both clips (forward kinematics of the source clip and of the result):

* **angle**: per mapped bone (a mapped joint and its primary mapped child, ``rig.retarget.bone_pairs``) and
  frame, the angle between the source bone and the target bone; median and 95th percentile (targets
  <= 5 deg and <= 15 deg);
* **all bones** (no target, for the record): the same over every mapped joint and its nearest mapped
  ancestor, which adds the offset bones a branch joint cannot all align (hips to thighs, chest to
  clavicles: the rigs place those joints differently);
* **skate**: mean horizontal speed of the ankles over the source's contact frames, the target's against
  the source's times the leg-length scale ``k`` (target: not more);
* **root**: largest horizontal distance between the target's hips and ``k`` times the source's hips, as a
  percentage of the stride (the mean distance between consecutive plants of one foot in the scaled source,
  or the target's leg length when a foot plants fewer than twice); target <= 5 %.

Prints one row per pair and the pairs that miss a target. Not a test.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT / "src") not in sys.path:
    sys.path.insert(0, str(ROOT / "src"))

from drawover.io.load import load_character  # noqa: E402
from drawover.io.motion import motion_fps  # noqa: E402
from drawover.rig.body_roles import node_index  # noqa: E402
from drawover.rig.fk import forward_kinematics  # noqa: E402
from drawover.rig.foot_contacts import contact_runs, skate  # noqa: E402
from drawover.rig.retarget import bone_pairs, leg_length, retarget_full  # noqa: E402

ASSETS = ROOT.parent / "shared" / "assets"
MOTIONS = (
    "bvh_cmu_131_01_walk/131_01.bvh",
    "bvh_cmu_pirouette_dance/pirouette.bvh",
    "bvh_cmu_jumping_jacks/jumping_jacks.bvh",
    "bvh_cmu_135_frontkick/frontkick001.bvh",
    "bvh_animdrawings_zombie/zombie.bvh",
    "bvh_animdrawings_jesse_dance/jesse_dance.bvh",
)
CHARACTERS = (
    "CesiumMan/CesiumMan.glb",
    "RiggedFigure/RiggedFigure.glb",
    "Quaternius_Knight/KnightCharacter.glb",
    "Quaternius_PlatformerCharacter/Character.glb",
    "RobotExpressive/RobotExpressive.glb",
)
TARGETS = {"median_deg": 5.0, "p95_deg": 15.0, "root_pct": 5.0}


def bone_angles(source, source_clip, target, result) -> np.ndarray:
    """Angle (degrees) between every mapped source bone and its target bone at every frame. ``(T, B)``."""
    xs = forward_kinematics(source.skeleton, source_clip)[..., :3, 3]
    xt = forward_kinematics(target.skeleton, result.clip)[..., :3, 3]
    bones = np.array(bone_pairs(source.skeleton, target.skeleton, result.joint_map))
    u = xs[:, bones[:, 1]] - xs[:, bones[:, 0]]
    v = xt[:, bones[:, 3]] - xt[:, bones[:, 2]]
    cos = np.sum(u * v, -1) / np.maximum(np.linalg.norm(u, axis=-1) * np.linalg.norm(v, axis=-1), 1e-12)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def all_bone_angles(source, source_clip, target, result) -> np.ndarray:
    """Like :func:`bone_angles` over every mapped joint and its nearest mapped ancestor (offset bones too:
    hips to thighs, chest to clavicles), skipping bones under 1 % of the height on either side. ``(T, B)``."""
    sk_s, sk_t = source.skeleton, target.skeleton
    pairs = {node_index(sk_s, a): node_index(sk_t, b) for a, b in result.joint_map.pairs}
    xs = forward_kinematics(sk_s, source_clip)[..., :3, 3]
    xt = forward_kinematics(sk_t, result.clip)[..., :3, 3]
    hs, ht = np.ptp(xs[0, sk_s.is_joint, 1]), np.ptp(xt[0, sk_t.is_joint, 1])
    bones = []
    for s, t in pairs.items():  # nearest mapped ancestor of each mapped joint
        p = int(sk_s.parents[s])
        while p >= 0 and p not in pairs:
            p = int(sk_s.parents[p])
        if p >= 0:
            bones.append((p, s, pairs[p], t))
    b = np.array(bones)
    u = xs[:, b[:, 1]] - xs[:, b[:, 0]]
    v = xt[:, b[:, 3]] - xt[:, b[:, 2]]
    keep = (np.linalg.norm(u[0], axis=-1) > 0.01 * hs) & (np.linalg.norm(v[0], axis=-1) > 0.01 * ht)
    u, v = u[:, keep], v[:, keep]
    cos = np.sum(u * v, -1) / np.maximum(np.linalg.norm(u, axis=-1) * np.linalg.norm(v, axis=-1), 1e-12)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def measure(source, source_clip, target, *, plant_feet: bool = True) -> dict:
    """Retarget ``source_clip`` onto ``target`` and measure it (see the module notes). Returns a dict of numbers."""
    t0 = time.perf_counter()
    res = retarget_full(source, source_clip, target, plant_feet=plant_feet)
    seconds = time.perf_counter() - t0
    ang = bone_angles(source, source_clip, target, res)
    every = all_bone_angles(source, source_clip, target, res)
    xs = forward_kinematics(source.skeleton, source_clip)[..., :3, 3]
    xt = forward_kinematics(target.skeleton, res.clip)[..., :3, 3]
    fps, k = source_clip.fps, res.scale
    skate_src = k * skate(xs[:, res.source_feet], res.contacts, fps)
    skate_tgt = skate(xt[:, res.target_feet], res.contacts, fps)
    hips_s = node_index(source.skeleton, res.joint_map.roles["Hips"][0])
    hips_t = node_index(target.skeleton, res.joint_map.roles["Hips"][1])
    root_err = float(np.linalg.norm((xt[:, hips_t] - k * xs[:, hips_s])[:, [0, 2]], axis=-1).max())
    steps = []
    for f in range(2):  # consecutive plants of one foot, in the scaled source
        plants = [k * xs[s:e, res.source_feet[f]].mean(axis=0) for s, e in contact_runs(res.contacts[:, f])]
        steps += [float(np.linalg.norm((b - a)[[0, 2]])) for a, b in zip(plants, plants[1:], strict=False)]
    roles_t = {r: node_index(target.skeleton, b) for r, (_, b) in res.joint_map.roles.items()}
    stride = float(np.mean(steps)) if len(steps) >= 2 else leg_length(target.skeleton, roles_t)
    return {
        "frames": source_clip.n_frames,
        "fps": fps,
        "scale": k,
        "bones": int(ang.shape[1]),
        "median_deg": float(np.median(ang)),
        "p95_deg": float(np.percentile(ang, 95)),
        "max_deg": float(ang.max()),
        "all_bones_median_deg": float(np.median(every)),
        "all_bones_p95_deg": float(np.percentile(every, 95)),
        "skate_source": skate_src,
        "skate_target": skate_tgt,
        "contact_fraction": float(res.contacts.mean()),
        "root_err": root_err,
        "stride": stride,
        "root_pct": 100.0 * root_err / stride if stride > 0 else 0.0,
        "seconds": seconds,
    }


def misses(m: dict) -> list[str]:
    """The targets a measurement misses, as short phrases."""
    out = [f"{key} {m[key]:.2f} > {lim:g}" for key, lim in TARGETS.items() if m[key] > lim]
    if m["skate_target"] > m["skate_source"] * 1.0 + 1e-9:
        out.append(f"skate {m['skate_target']:.4f} > source {m['skate_source']:.4f}")
    return out


def run(fps: float | None = None) -> list[dict]:
    """Every pair, measured. Rows hold ``motion``, ``character`` and :func:`measure`'s numbers."""
    rows = []
    targets = {c: load_character(ASSETS / c) for c in CHARACTERS}
    for mpath in MOTIONS:
        motion = load_character(ASSETS / mpath)
        clip = motion.clip(None, motion_fps(motion) if fps is None else fps)
        for cpath, target in targets.items():
            rows.append({"motion": Path(mpath).name, "character": Path(cpath).name, **measure(motion, clip, target)})
    return rows


def table(rows: list[dict]) -> str:
    head = ("| motion | character | frames | k | bones | median deg | p95 deg | all bones median / p95 deg "
            "| skate target / source (units/s) | root % stride | s |")  # fmt: skip
    lines = [head, "|" + "---|" * 11]
    for r in rows:
        lines.append(
            f"| {r['motion']} | {r['character']} | {r['frames']} @ {r['fps']:g} | {r['scale']:.2f} | {r['bones']} | "
            f"{r['median_deg']:.2f} | {r['p95_deg']:.2f} | {r['all_bones_median_deg']:.2f} / "
            f"{r['all_bones_p95_deg']:.2f} | {r['skate_target']:.4f} / {r['skate_source']:.4f} | "
            f"{r['root_pct']:.2f} | {r['seconds']:.2f} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fps", type=float, default=None, help="resample every motion at this rate (default: its own)")
    args = ap.parse_args(argv)
    if not ASSETS.is_dir():
        print(f"skipped: {ASSETS} is absent")
        return 0
    rows = run(args.fps)
    print("## Retargeting: 6 BVH motions x 5 glTF characters\n")
    print(table(rows))
    missed = [(r, misses(r)) for r in rows if misses(r)]
    print(f"\n{len(rows) - len(missed)} of {len(rows)} pairs meet every target "
          f"(median <= 5 deg, p95 <= 15 deg, skate <= source x k, root <= 5 % of stride).")  # fmt: skip
    for r, why in missed:
        print(f"- {r['motion']} -> {r['character']}: {'; '.join(why)}")
    medians = np.array([r["median_deg"] for r in rows])
    worst = max(r["p95_deg"] for r in rows)
    print(f"\nmedian of the per-pair medians {np.median(medians):.2f} deg; worst p95 {worst:.2f} deg")
    return 0


if __name__ == "__main__":
    sys.exit(main())
