"""Issue 12's yardstick: is the result right in 3D, not only in the drawing's view?

``python -m benchmarks --only witness [--quick]`` (results into ``results.json`` and ``RESULTS.md``), or
``python benchmarks/bench_witness.py [--quick]`` (tables printed only).

**Cases** (:func:`drawover.demo.ground_truth.make_case`): the demo creature dancing and every skinned character of
../shared/assets with a usable clip (:data:`CHARACTERS`; :data:`SKIPPED` says which are left out and why), the
clip's automatic camera at 640x480 (``clip_camera(c, clip, "auto", 640, 480)``), te drawn at 30–70 % of the clip,
``before = after = min(8, room)``, and make_case's default image-plane change (a 12 px bulge and 6 px shear over
the upper part of the character) on top of the true pose edit. Four kinds (each character gets the kinds
:data:`PLAN` gives it, the same in every set: 13 cases a set, about 7 minutes a set on a 2-core machine;
``python benchmarks/bench_witness.py --every-kind`` runs all four kinds on every character):

* *moderate*: 4–6 joints (subtree carrying 3–60 % of the skin weight) turned 20–35° about random axes;
* *large*: one or two limbs (upper arm, thigh or head: :data:`CHARACTERS`) swung 60–150° about a random axis
  perpendicular to the bone;
* *root*: only a root move of 8–15 % of the height in a random direction of the drawing's image plane;
* *messy*: a moderate pose drawn messily: wobble 1–3 px, gaps 10–20 % of every stroke, 10–20 groups of
  hatching, 1–3 stray strokes outside the body (:class:`~drawover.demo.drawing.DrawingStyle`).

Other drawings use :func:`~drawover.demo.ground_truth.case_drawing`'s default style. Everything random comes from
``numpy.random.default_rng((set seed, character, kind))``: the *tuned* set is seed 0 (the one to develop on),
the *fresh* set seed 2026 (never looked at while tuning), the *after* set seed 1218 (chosen once the pose fit's
code and defaults were frozen on 2026-12-18); they are reported apart.

**Modes**, each through :func:`drawover.stylize.pipeline.stylize` on the case's shot
(:func:`~drawover.demo.ground_truth.anchored_shot` with the drawing written as a PNG), from the unedited clip:

* *true pose + 4 anchors*: the true pose edit and 4 anchors an animator would click
  (:func:`~drawover.demo.ground_truth.drawing_anchors`): the anchored path;
* *auto pose*: ``pose: "auto"`` with dense pairs as the quality table gives them
  (:func:`benchmarks.quality.drawn_pairs`) and make_case's 16 anchors;
* *true pose + auto anchors*: the true pose edit, ``anchors: "auto"``;
* *both auto*: ``pose: "auto"``, ``anchors: "auto"``: nothing but the drawing;
* *auto pose + 4 anchors*: ``pose: "auto"`` and the same 4 anchors.

A ``SolverError`` or other ``DrawoverError`` is a *refusal*: recorded with its message, no metrics.

**Measures** (:func:`~drawover.demo.ground_truth.range_errors`), over the eased range te-before .. te+after every
2nd frame (te included), against the truth (:func:`~drawover.demo.ground_truth.truth_vertices`), each beside the
same number for the *unedited* motion (the original clip, no edit, no warp: doing nothing):

* 3D vertex error (mean over vertices and frames, % of height), over the range and at te, and its ratio to the
  unedited motion's;
* witness chamfer: mean symmetric chamfer (px) of the visible lines against the truth's, seen from the witness
  camera, the drawing's camera turned by :data:`WITNESS_DEG` = 75° about the vertical axis through the character
  (:func:`~drawover.demo.ground_truth.witness_camera`), averaged over the range; and its ratio;
* chamfer at te from the drawing's camera against the drawing's true stroke centrelines.

**Summary per set and mode**, over all cases of the set (a refusal meets no criterion): the share with 3D ratio
≤ 0.6, with 3D ratio ≤ 1.0 (no worse than doing nothing), with witness chamfer ≤ the unedited motion's, with
chamfer at te ≤ 2 px; for the large cases, the share that cut the line distance at te by ≥ 70 % from the
unedited motion's (chamfer ratio ≤ 0.3). ``--quick``: three tuned cases and two modes, every 4th frame.
"""

from __future__ import annotations

import dataclasses
import tempfile
import time
import zlib
from pathlib import Path

import numpy as np

SECTION = "witness"
ASSETS = Path(__file__).resolve().parents[1].parent / "shared" / "assets"
SIZE = (640, 480)
WITNESS_DEG = 75.0
SETS = {"tuned": 0, "fresh": 2026, "after": 1218}
KINDS = ("moderate", "large", "root", "messy")
MODES = ("true pose + 4 anchors", "auto pose", "true pose + auto anchors", "both auto", "auto pose + 4 anchors")
QUICK_CASES = (("creature", "moderate"), ("creature", "large"), ("CesiumMan", "root"))
QUICK_MODES = ("true pose + 4 anchors", "both auto")
_LIMBS = ("UpperArm.L", "UpperArm.R", "UpperLeg.L", "UpperLeg.R", "Head")
CHARACTERS = {
    # name: (asset path or None for the demo creature, clip, limbs of the large cases: upper arms, thighs, head)
    "creature": (None, 0, ("upper_arm_L", "upper_arm_R", "thigh_L", "thigh_R", "head")),
    "CesiumMan": ("CesiumMan/CesiumMan.glb", 0,
                  ("Skeleton_arm_joint_L__4_", "Skeleton_arm_joint_R", "leg_joint_L_1", "leg_joint_R_1")),
    "RiggedFigure": ("RiggedFigure/RiggedFigure.glb", 0,
                     ("arm_joint_L_1", "arm_joint_R_1", "leg_joint_L_1", "leg_joint_R_1", "neck_joint_1")),
    "Fox": ("Fox/Fox.glb", "Walk",
            ("b_LeftUpperArm_09", "b_RightUpperArm_06", "b_LeftLeg01_015", "b_RightLeg01_019", "b_Neck_04")),
    "Knight": ("Quaternius_Knight/KnightCharacter.glb", "HumanArmature|Walking", _LIMBS),
    "PlatformerCharacter": ("Quaternius_PlatformerCharacter/Character.glb", "CharacterArmature|Walk", _LIMBS),
    "RobotExpressive": ("RobotExpressive/RobotExpressive.glb", "Walking", _LIMBS),
}  # fmt: skip
# the kinds each character gets in each set (the same in both): two each, one for RobotExpressive (the heaviest
# mesh), so 13 cases a set, every kind on three or four characters. A case takes 15-70 s through the five modes on
# a busy 2-core machine and the section must stay within about 15 minutes; --every-kind runs all four kinds on
# every character (56 cases, about four times as long).
PLAN = {"creature": ("moderate", "large"), "CesiumMan": ("root", "messy"), "RiggedFigure": ("large", "root"),
        "Fox": ("moderate", "messy"), "Knight": ("large", "messy"), "PlatformerCharacter": ("moderate", "root"),
        "RobotExpressive": ("large",)}  # fmt: skip
SKIPPED = {
    "RecursiveSkeletons": "not a character: four twisting columns of one reused mesh on 840 joints (a stress test "
    "of glTF skins, not something an animator draws over); no upper arm, thigh or head for the large cases",
    "RiggedSimple": "not a character: a two-bone cylinder",
    "SimpleSkin": "not a character: a 10-vertex strip on two bones",
}


def load(name: str, loaded: dict):
    """``(character, clip, camera, posed vertices of the clip, skin share per node)`` of ``name``, cached."""
    if name not in loaded:
        from benchmarks._util import creature_clip_camera
        from drawover.io.load import load_character
        from drawover.rig.skinning import pose_clip
        from drawover.view.sequence import clip_camera

        rel, clip_id, _ = CHARACTERS[name]
        if rel is None:
            c, clip, cam = creature_clip_camera(*SIZE)
        else:
            c = load_character(ASSETS / rel)
            clip = c.clip(clip_id, 24)
            cam = clip_camera(c, clip, "auto", *SIZE)
        V = pose_clip(c, clip, np.arange(0, clip.n_frames, max(1, clip.n_frames // 12)))
        loaded[name] = (c, clip, cam, V, _subtree_share(c))
    return loaded[name]


def _subtree_share(c) -> np.ndarray:
    """Share of the skin weight carried by each node's subtree. ``-> (n_nodes,)``."""
    sk, mesh = c.skeleton, c.mesh
    below = np.eye(sk.n_nodes, dtype=bool)  # below[j, n]: n is j or under it (parents come first)
    for n in range(sk.n_nodes):
        if sk.parents[n] >= 0:
            below[:, n] |= below[:, sk.parents[n]]
    return (mesh.dense_weights() @ below[:, mesh.bone_node].T.astype(float)).mean(axis=0)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def case_spec(name: str, kind: str, set_seed: int, loaded: dict) -> dict:
    """The random choices of one case: te, the true pose edit, the drawing's style and seed (see the docstring)."""
    c, clip, cam, Vclip, share = load(name, loaded)
    rng = np.random.default_rng((set_seed, list(CHARACTERS).index(name), KINDS.index(kind)))
    sk = c.skeleton
    T = clip.n_frames
    te = int(round(rng.uniform(0.3, 0.7) * (T - 1)))
    joints, root = {}, np.zeros(3)
    if kind in ("moderate", "messy"):
        cand = [int(j) for j in sk.joint_indices if 0.03 <= share[j] <= 0.6]
        for j in rng.choice(cand, size=min(int(rng.integers(4, 7)), len(cand)), replace=False):
            joints[sk.names[j]] = _unit(rng.normal(size=3)) * np.radians(rng.uniform(20, 35))
    elif kind == "large":
        limbs = CHARACTERS[name][2]
        for n in rng.choice(limbs, size=int(rng.integers(1, 3)), replace=False):
            j = sk.index(str(n))
            bone = sk.rest_translation[sk.parents == j].sum(axis=0)  # towards the children, in the joint's frame
            axis = rng.normal(size=3)
            if np.linalg.norm(bone) > 0:
                axis -= (axis @ _unit(bone)) * _unit(bone)  # a swing, not a twist about the bone
            joints[str(n)] = _unit(axis) * np.radians(rng.uniform(60, 150))
    else:  # root: a move in the drawing's image plane
        from drawover.rig.skinning import pose_clip

        height = float(np.ptp(pose_clip(c, clip, [te])[0, :, 1]))
        phi = rng.uniform(0, 2 * np.pi)
        R = cam.T_world_camera[:3, :3]
        root = (np.cos(phi) * R[:, 0] + np.sin(phi) * R[:, 1]) * rng.uniform(0.08, 0.15) * height
    style = None
    if kind == "messy":
        from drawover.demo.drawing import DrawingStyle

        style = DrawingStyle(
            wobble_px=float(rng.uniform(1, 3)),
            gap_fraction=float(rng.uniform(0.10, 0.20)),
            extra_strokes=int(rng.integers(10, 21)),
            stray_strokes=int(rng.integers(1, 4)),
        )
    return {"character": name, "kind": kind, "te": te, "joints": joints, "root_offset": root, "style": style,
            "drawing_seed": int(rng.integers(2**31))}  # fmt: skip


def _shots(c, case, drawing, png: Path, modes, pair_seed: int) -> dict:
    """The shot of every mode (see the docstring)."""
    from benchmarks.quality import drawn_pairs
    from drawover.demo.ground_truth import anchored_shot, drawing_anchors

    ex = case.shot.examples[0]
    four = drawing_anchors(c, case, drawing, 4) if any("4 anchors" in m for m in modes) else ()
    base = anchored_shot(case, png, ())

    def shot(**kw):
        return dataclasses.replace(base, examples=(dataclasses.replace(base.examples[0], **kw),))

    make = {
        "true pose + 4 anchors": lambda: shot(anchors=four),
        "auto pose": lambda: shot(pose="auto", anchors=ex.anchors, pairs=drawn_pairs(ex.pairs, pair_seed)),
        "true pose + auto anchors": lambda: shot(anchors="auto"),
        "both auto": lambda: shot(pose="auto", anchors="auto"),
        "auto pose + 4 anchors": lambda: shot(pose="auto", anchors=four),
    }
    return {m: make[m]() for m in modes}


def run_case(spec: dict, loaded: dict, modes, step: int, folder: Path) -> dict:
    """One case through every mode: ``{"character", "kind", ..., "unedited": {...}, "modes": {mode: ...}}``."""
    from drawover.demo.ground_truth import (
        case_drawing,
        make_case,
        range_errors,
        range_frames,
        range_truth,
        truth_vertices,
        witness_camera,
    )
    from drawover.errors import DrawoverError
    from drawover.stylize.pipeline import stylize

    name, kind, te = spec["character"], spec["kind"], spec["te"]
    c, clip, cam, Vclip, _ = load(name, loaded)
    room = min(8, te, clip.n_frames - 1 - te)
    case = make_case(c, clip, cam, te, room, room, spec["joints"], root_offset=tuple(spec["root_offset"]))
    drawing = case_drawing(c, case, seed=spec["drawing_seed"], style=spec["style"])
    png = drawing.write(folder, f"{name}_{kind}")["png"]
    frames = range_frames(case, step)
    framed = np.concatenate([Vclip.reshape(-1, 3), truth_vertices(c, case, frames).reshape(-1, 3)])
    witness = witness_camera(cam, framed, WITNESS_DEG)  # the clip and the truth over the range in view
    truth = range_truth(c, case, frames, witness, drawing)
    out = {"character": name, "kind": kind, "te": te, "range": [te - room, te + room], "height": case.height,
           "joints_deg": {n: [round(float(x), 2) for x in np.degrees(v)] for n, v in spec["joints"].items()},
           "root_offset": [float(x) for x in spec["root_offset"]], "unedited": truth.unedited.as_dict(),
           "modes": {}}  # fmt: skip
    shots = _shots(c, case, drawing, png, modes, zlib.crc32(f"{name}/{kind}/{te}".encode()))
    for mode, shot in shots.items():
        t0 = time.perf_counter()
        try:
            res = stylize(shot, c, clip, cam)
        except DrawoverError as exc:  # the pose fit's "could not fit" (SolverError), or a shot it makes invalid
            out["modes"][mode] = {"refused": str(exc), "seconds": time.perf_counter() - t0}
            continue
        seconds = time.perf_counter() - t0
        out["modes"][mode] = {**range_errors(c, res, case, truth=truth).as_dict(), "seconds": seconds}
        if res.reports[0].pose_fit is not None:  # what the fit reached (report.json has the rest)
            out["modes"][mode]["pose_fit"] = _fit_summary(res.reports[0].pose_fit)
    return out


def _fit_summary(report: dict) -> dict:
    """The parts of report.json's ``pose_fit`` entry worth keeping per case: message, residuals, pose, flags."""
    keep = ("message", "residual_px_before", "residual_px_after", "seconds", "pose", "prior_cost")
    return {**{k: report[k] for k in keep if k in report}, "flags": [f["message"] for f in report.get("flags", ())],
            "alternatives": len(report.get("alternatives", ()))}  # fmt: skip


def cases(quick: bool, every_kind: bool = False) -> list[tuple[str, str, str]]:
    """``(set, character, kind)`` of every case run: :data:`PLAN` in each set (``every_kind``: all four kinds on
    every character), or :data:`QUICK_CASES`."""
    if quick:
        return [("tuned", name, kind) for name, kind in QUICK_CASES]
    return [(s, name, kind) for s in SETS for name in CHARACTERS for kind in (KINDS if every_kind else PLAN[name])]


def run(quick: bool, log=print, every_kind: bool = False) -> dict:
    """Every case of :func:`cases` through every mode; ``{"cases", "failures", "skipped", "summary", ...}``."""
    import datetime

    from benchmarks._util import failure

    modes = QUICK_MODES if quick else MODES
    step = 4 if quick else 2
    loaded: dict = {}
    results, failures = [], []
    skipped = [{"case": n, "why": why} for n, why in SKIPPED.items()]
    t_all = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        for set_name, name, kind in cases(quick, every_kind):
            rel = CHARACTERS[name][0]
            if rel is not None and not (ASSETS / rel).is_file():
                skipped.append({"case": f"{set_name}/{name}/{kind}", "why": f"asset missing: {ASSETS / rel}"})
                continue
            t0 = time.perf_counter()
            try:
                r = run_case(case_spec(name, kind, SETS[set_name], loaded), loaded, modes, step, Path(tmp))
            except Exception as exc:  # noqa: BLE001 - one broken case must not hide the others
                failures.append({"case": f"{set_name}/{name}/{kind}", "error": failure(exc)})
                log(f"  witness {set_name}/{name}/{kind}: FAILED {failure(exc)}")
                continue
            r["set"] = set_name
            results.append(r)
            log(f"  witness {set_name}/{name}/{kind} te={r['te']} ({time.perf_counter() - t0:.0f} s): "
                + "; ".join(f"{m}: " + ("refused" if "refused" in v else f"3D x{v['vertex_range_ratio']:.2f}")
                            for m, v in r["modes"].items()))  # fmt: skip
    return {"cases": results, "failures": failures, "skipped": skipped, "modes": list(modes),
            "witness_deg": WITNESS_DEG, "size": list(SIZE), "frame_step": step,
            "summary": summarize(results, modes), "seconds": time.perf_counter() - t_all,
            "date": datetime.datetime.now().strftime("%Y-%m-%d %H:%M")}  # fmt: skip


CRITERIA = {
    # name: (test on a mode's numbers, which cases count)
    "3D ratio <= 0.6": (lambda v: v["vertex_range_ratio"] <= 0.6, None),
    "3D ratio <= 1.0": (lambda v: v["vertex_range_ratio"] <= 1.0, None),
    "witness <= unedited": (lambda v: v["witness_range_ratio"] <= 1.0, None),
    "chamfer at te <= 2 px": (lambda v: v["chamfer_te"] <= 2.0, None),
    "large: >= 70 % less line distance at te": (lambda v: v["chamfer_te_ratio"] <= 0.3, "large"),
}


def summarize(results: list[dict], modes=MODES) -> dict:
    """Per set and mode: how many cases, refused, the share meeting each of :data:`CRITERIA` (a refusal meets
    none) and the medians of the answered cases."""
    out: dict = {}
    for set_name in SETS:
        for mode in modes:
            ran = [r for r in results if r.get("set") == set_name and mode in r["modes"]]
            if not ran:
                continue
            vals = [r["modes"][mode] for r in ran]
            ok = [v for v in vals if "refused" not in v]
            s: dict = {"n": len(vals), "refused": len(vals) - len(ok)}
            for crit, (test, kind) in CRITERIA.items():
                pool = [r["modes"][mode] for r in ran if kind is None or r["kind"] == kind]
                met = sum(1 for v in pool if "refused" not in v and bool(test(v)))
                s[crit] = {"met": met, "of": len(pool), "share": met / len(pool) if pool else float("nan")}
            for m in ("vertex_range", "vertex_range_ratio", "vertex_te", "witness_range", "witness_range_ratio",
                      "chamfer_te", "chamfer_te_ratio", "seconds"):  # fmt: skip
                s[f"median_{m}"] = float(np.median([v[m] for v in ok])) if ok else float("nan")
            out.setdefault(set_name, {})[mode] = s
    return out


def _pct(x) -> str:
    return "—" if x is None or not np.isfinite(x) else f"{100 * x:.2f}"


def _num(x, fmt: str = ".2f") -> str:
    return "—" if x is None or not np.isfinite(x) else format(x, fmt)


def _share(c: dict) -> str:
    return f"{c['met']}/{c['of']}" + (f" ({100 * c['share']:.0f} %)" if c["of"] else "")


def markdown(w: dict) -> list[str]:
    """RESULTS.md's lines for the section's results ``w`` (what :func:`run` returns)."""
    modes = w["modes"]
    crit = list(CRITERIA)
    L = [f"Witness camera: the drawing's camera turned {w['witness_deg']:.0f}° about the vertical axis through the "
         f"character; {w['size'][0]}x{w['size'][1]}; the eased range every {w['frame_step']} frames (te included). "
         "Ratios are the result's error over the unedited motion's (doing nothing): below 1 is better. Shares are "
         "over all cases of the set, a refusal meeting none. Method: `benchmarks/bench_witness.py`.", ""]  # fmt: skip
    for set_name, seed in SETS.items():
        summ = w["summary"].get(set_name)
        if not summ:
            continue
        L += [f"**{set_name} set** (seed {seed})", "",
              "| mode | cases | refused | " + " | ".join(crit) + " | median 3D ratio | median witness ratio "
              "| median chamfer at te (px) | median s |",
              "|---|---|---|" + "---|" * len(crit) + "---|---|---|---|"]  # fmt: skip
        for mode in modes:
            s = summ.get(mode)
            if s is None:
                continue
            L.append(f"| {mode} | {s['n']} | {s['refused']} | " + " | ".join(_share(s[c]) for c in crit)
                     + f" | {_num(s['median_vertex_range_ratio'])} | {_num(s['median_witness_range_ratio'])} | "
                     f"{_num(s['median_chamfer_te'])} | {_num(s['median_seconds'], '.1f')} |")  # fmt: skip
        L.append("")
    L += _cases_md(w)
    if w.get("skipped"):
        L += ["", "Left out:", ""] + [f"- {f['case']}: {f['why']}" for f in w["skipped"]]
    if w.get("failures"):
        L += ["", "Cases that failed:", ""] + [f"- {f['case']}: {f['error']}" for f in w["failures"]]
    return L


def _cases_md(w: dict) -> list[str]:
    """Per set, every case and mode (in a <details>), and the refusals' messages."""
    L = []
    for set_name in SETS:
        rows = [r for r in w["cases"] if r.get("set") == set_name]
        if not rows:
            continue
        L += ["", f"<details><summary>{set_name} set, every case (3D error % of height; witness and te chamfer "
              "px; ratio to the unedited motion in brackets)</summary>", "",
              "| character | kind | te (range) | mode | 3D over range | 3D at te | witness | chamfer at te | s |",
              "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
        refusals = []
        for r in rows:
            u = r["unedited"]
            head = f"| {r['character']} | {r['kind']} | {r['te']} ({r['range'][0]}–{r['range'][1]}) |"
            L.append(f"{head} *unedited* | {_pct(u['vertex_range'])} | {_pct(u['vertex_te'])} | "
                     f"{_num(u['witness_range'])} | {_num(u['chamfer_te'])} | |")  # fmt: skip
            for mode, v in r["modes"].items():
                if "refused" in v:
                    L.append(f"{head} {mode} | refused | | | | {_num(v['seconds'], '.1f')} |")
                    refusals.append(f"- {r['character']} / {r['kind']} / {mode}: {v['refused']}")
                    continue
                L.append(f"{head} {mode} | {_pct(v['vertex_range'])} ({_num(v['vertex_range_ratio'])}) | "
                         f"{_pct(v['vertex_te'])} ({_num(v['vertex_te_ratio'])}) | {_num(v['witness_range'])} "
                         f"({_num(v['witness_range_ratio'])}) | {_num(v['chamfer_te'])} ({_num(v['chamfer_te_ratio'])})"
                         f" | {_num(v['seconds'], '.1f')} |")  # fmt: skip
        L += ["", *(["Refusals:", "", *refusals, ""] if refusals else []), "</details>"]
    return L


def main(argv: list[str] | None = None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="python benchmarks/bench_witness.py", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help=f"{len(QUICK_CASES)} cases x {len(QUICK_MODES)} modes")
    ap.add_argument("--every-kind", action="store_true", help="all four kinds on every character (about 4x longer)")
    args = ap.parse_args(argv)
    w = run(args.quick, every_kind=args.every_kind)
    print("\n".join(markdown(w)))
    print(f"\n{len(w['cases'])} cases in {w['seconds']:.0f} s")
    return 0


if __name__ == "__main__":
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    sys.exit(main())
