"""The quality table: the paper's experiments on ground-truth cases (known pose offset + known displacement).

Cases: :func:`drawover.demo.ground_truth.make_case` (default field: a 12 px bulge + 6 px shear over the
upper part of the character) over the demo creature and the humanoid characters of ../shared/assets
(CesiumMan, RiggedFigure, Quaternius Knight and PlatformerCharacter), three cameras each (``auto``, and the
auto camera turned about the vertical axis through the character by +50° and -80°), and two example frames
each (40 % and 60 % into the clip, range ``before = after = min(8, room)``), 640x480.

Correspondences given to the pipeline ("the drawing"), exactly:

* **dense pairs**: make_case's pairs (points every 6 px along every visible line of the true frame), every
  2nd one kept (so ~12 px apart), each drawing position moved by a wobble of N(0, 0.5 px) per axis
  (seeded), and gaps: the pairs in order, in runs of 10, each run dropped with probability 0.2 (seeded);
  plus make_case's 16 vertex anchors at their exact positions;
* **anchors only** (the 4 / 8 / 16 rows): no pairs, the first n of make_case's farthest-point vertex
  anchors (identical to ``make_case(..., n_anchors=n)``, whose choice is greedy and nests).

Conditions: *multi-layer* (the pipeline as shipped: layered, true pose edit, dense pairs); *single-layer*
(``layers="single"``, the paper's Fig. 6 ablation); *no motion edit* (the same drawing, the example's pose
edit removed: the warp must carry the whole change, and the frames away from te follow the unedited
skeleton); *T^R = (T^-1)^T* (the multi-layer result propagated with the inverse transpose, implemented
here in benchmarks/ only); *n anchors* (anchors only).

The automatic rows (issue 7) get an actual drawing of the true frame: :func:`~drawover.demo.ground_truth.case_drawing`
(1–6 px strokes, ±1.5 px wobble, gaps, interior strokes; seeded per case), written as a PNG:

* *auto pose*: the multi-layer shot (same dense pairs and 16 anchors) with ``pose: "auto"``: the pose is fitted
  to the drawing and the 16 anchors, starting from the unedited clip;
* *auto anchors*: the true pose edit, ``anchors: "auto"`` on the drawing, no pairs;
* *auto pose + auto anchors*: the whole automatic path, nothing given but the drawing;
* *auto pose + 4 anchors*: ``pose: "auto"`` and 4 anchors an animator would click on the drawing
  (:func:`~drawover.demo.ground_truth.drawing_anchors`), no pairs;
* *4 anchors on the drawing*: the true pose edit and those 4 anchors, no pairs: the anchored path as an
  animator meets it (lines traced between the anchors and snapped to the drawing), where the *4 anchors*
  row above has no drawing to trace and uses the anchors alone.

They run on the ``auto`` camera's cases only (ten cases: five characters, two frames each) to keep the section's
time reasonable: each pose fit at 640x480 takes seconds. Where the pipeline refuses (the pose fit's ``SolverError``:
the drawing does not fit; or any other ``DrawoverError``), the condition has no metrics for that case and is counted
as *refused*; its medians are over the other cases. The vertex error of the *auto pose* rows is large by nature: a
pose that matches the drawing in the image need not match the true pose in depth; the chamfer is the figure to read.

Errors, against the truth of :func:`~drawover.demo.ground_truth.truth_vertices`, at te and averaged over the
frames of the range (te - before .. te + after, every 2nd frame, te included):

* vertex error: mean over all vertices of ``|v - v_true|``, as a fraction of the character's height;
* chamfer: mean symmetric chamfer distance (px) between the visible lines (silhouettes, creases,
  boundaries) the renderer draws on result and truth (``drawover.stylize.chamfer``);
* silhouette IoU: of the two coverage masks;
* overlap vertices (at te): vertices hidden behind a part of another bone (their pixel shows a face whose
  dominant bone differs from theirs, 2 % of the height nearer) — where a single layer drags the body along
  with the limb in front; a case with >= 20 of them is an *overlap case*;
* fold-overs: the pipeline's report (front-facing triangles whose image flips at te).
"""

from __future__ import annotations

import dataclasses
import zlib
from pathlib import Path

import numpy as np

from benchmarks._util import failure

ASSETS = Path(__file__).resolve().parents[1].parent / "shared" / "assets"
SIZE = (640, 480)

CHARACTERS = {
    # name: (asset path or None for the creature, clip, pose-edit joints)
    "creature": (None, 0, {"antenna1_L": (0.0, 0.0, 0.5), "thigh_L": (0.6, 0.0, 0.2)}),
    "CesiumMan": ("CesiumMan/CesiumMan.glb", 0, {"Skeleton_arm_joint_L__4_": (0.0, 0.3, 0.4)}),
    "RiggedFigure": ("RiggedFigure/RiggedFigure.glb", 0, {"arm_joint_L_2": (0.0, 0.3, 0.4)}),
    "Knight": ("Quaternius_Knight/KnightCharacter.glb", "HumanArmature|Walking", {"UpperArm.L": (0.0, 0.3, 0.4)}),
    "PlatformerCharacter": (
        "Quaternius_PlatformerCharacter/Character.glb",
        "CharacterArmature|Walk",
        {"UpperArm.L": (0.0, 0.3, 0.4)},
    ),
}
CAMERA_YAWS = {"auto": 0.0, "auto+50°": 50.0, "auto-80°": -80.0}
AUTO_CAMERAS = ("auto",)  # the automatic rows run on these cameras' cases only (each pose fit takes seconds)


def load(name: str):
    from drawover.demo.creature import build_creature
    from drawover.demo.dance import dance_animation
    from drawover.io.load import load_character

    rel, clip_id, joints = CHARACTERS[name]
    if rel is None:
        c = build_creature()
        c = dataclasses.replace(c, animations=(dance_animation(c.skeleton),))
    else:
        c = load_character(ASSETS / rel)
    return c, c.clip(clip_id, 24), joints


def turned_camera(cam, V: np.ndarray, yaw_deg: float):
    """``cam`` turned by ``yaw_deg`` about the vertical axis through the centre of the posed vertices."""
    if yaw_deg == 0.0:
        return cam
    c = 0.5 * (V.reshape(-1, 3).min(0) + V.reshape(-1, 3).max(0))
    a = np.radians(yaw_deg)
    R = np.eye(4)
    R[[0, 0, 2, 2], [0, 2, 0, 2]] = [np.cos(a), np.sin(a), -np.sin(a), np.cos(a)]
    T, Ti = np.eye(4), np.eye(4)
    T[:3, 3], Ti[:3, 3] = c, -c
    return dataclasses.replace(cam, T_world_camera=T @ R @ Ti @ cam.T_world_camera)


def drawn_pairs(pairs, seed: int):
    """Every 2nd pair, wobble N(0, 0.5 px), runs of 10 dropped with probability 0.2 (see the docstring)."""
    rng = np.random.default_rng(seed)
    kept = list(pairs[::2])
    runs = np.arange(len(kept)) // 10
    drop = rng.uniform(size=runs.max(initial=0) + 1) < 0.2
    wob = rng.normal(0.0, 0.5, (len(kept), 2))
    return tuple(
        dataclasses.replace(p, xy=(p.xy[0] + wob[i, 0], p.xy[1] + wob[i, 1]))
        for i, p in enumerate(kept)
        if not drop[runs[i]]
    )


def tr_inverse_transpose_vertices(character, result, frames: np.ndarray) -> np.ndarray:
    """The paper's other propagation: ``M(t) = T^R M(te)`` with ``T^R = (T^-1)^T``, ``T = A(t) A(te)^-1``.

    So ``M(t) = A(t)^-T A(te)^T M(te)`` with the world offset ``M(te) = A(te) d``. Not a morph target:
    baked per frame. ``(T',) -> (T', V, 3)``.
    """
    from drawover.rig.fk import forward_kinematics
    from drawover.rig.skinning import blended_matrices, skinning_matrices

    mesh = character.mesh
    frames = np.asarray(frames, dtype=np.int64)
    zero = dataclasses.replace(result, offsets=np.zeros_like(result.offsets))
    from drawover.stylize.pipeline import stylized_vertices

    base = stylized_vertices(character, zero, frames)
    sub = result.clip.frames(frames)
    A_t = blended_matrices(mesh, skinning_matrices(mesh, forward_kinematics(character.skeleton, sub)))[..., :3]
    A_t_invT = np.swapaxes(np.linalg.inv(A_t), -1, -2)
    te = np.argmax(result.alpha, axis=0)  # each example's frame (alpha = 1 there)
    G_te = forward_kinematics(character.skeleton, result.clip.frames(te))
    A_te = blended_matrices(mesh, skinning_matrices(mesh, G_te))[..., :3]
    out = base.copy()
    for k in range(result.offsets.shape[0]):
        M_te = np.einsum("vij,vj->vi", A_te[k], result.offsets[k])
        carried = np.einsum("vji,vj->vi", A_te[k], M_te)  # A(te)^T M(te)
        out += result.alpha[frames, k][:, None, None] * np.einsum("tvij,vj->tvi", A_t_invT, carried)
    return out


class Metrics:
    """Silhouette/line/vertex errors of posed vertices against the truth of one case (truth cached)."""

    def __init__(self, character, case, frames: np.ndarray, te: int, weld):
        from drawover.demo.ground_truth import truth_vertices

        self.c, self.cam, self.frames, self.te, self.weld = character, case.camera, frames, te, weld
        self.faces = character.mesh.faces
        self.V_true = truth_vertices(character, case, frames)
        self.height = case.height
        self.true_lines = [self._lines(v) for v in self.V_true]
        self.true_mask = [self._mask(v) for v in self.V_true]
        self.overlap = self._overlap_vertices(self.V_true[list(frames).index(te)])

    def _lines(self, V):
        try:
            from drawover.stylize.chamfer import segment_points, visible_line_segments

            return segment_points(visible_line_segments(self.cam, V, self.faces, weld=self.weld), 0.5)
        except ImportError:  # before drawover.stylize.chamfer existed
            from drawover.view.render import RenderStyle, render_buffers

            fr = render_buffers(self.cam, V, self.faces, np.ones(4), RenderStyle(lines_only=True), weld=self.weld)
            seg = fr.lines.segments
            t = np.linspace(0, 1, 5)[:, None, None]
            return (seg[None, :, 0] * (1 - t) + seg[None, :, 1] * t).reshape(-1, 2)

    def _mask(self, V):
        from drawover.view.raster import rasterize

        return rasterize(self.cam, V, self.faces).face_id >= 0

    def _overlap_vertices(self, V) -> np.ndarray:
        from drawover.view.raster import rasterize

        mesh = self.c.mesh
        dom = mesh.bone_index[np.arange(mesh.n_vertices), np.argmax(mesh.bone_weight, axis=1)]
        rb = rasterize(self.cam, V, self.faces)
        xy, z = self.cam.project(V)
        H, W = rb.shape
        ij = np.floor(xy).astype(np.int64)
        ok = (z > 0) & (ij[:, 0] >= 0) & (ij[:, 0] < W) & (ij[:, 1] >= 0) & (ij[:, 1] < H)
        out = np.zeros(len(V), bool)
        idx = np.flatnonzero(ok)
        fid = rb.face_id[ij[idx, 1], ij[idx, 0]]
        zb = rb.depth[ij[idx, 1], ij[idx, 0]]
        shown = fid >= 0
        face_dom = dom[self.faces[np.maximum(fid, 0), 0]]
        out[idx] = shown & (face_dom != dom[idx]) & (zb < z[idx] - 0.02 * self.height)
        return out

    def evaluate(self, V_all: np.ndarray) -> dict:
        try:
            from drawover.stylize.chamfer import chamfer, iou

            cham = lambda a, b: chamfer(a, b).symmetric  # noqa: E731
        except ImportError:
            from scipy.spatial import cKDTree

            iou = lambda a, b: float((a & b).sum() / max((a | b).sum(), 1))  # noqa: E731

            def cham(a, b):
                return 0.5 * (cKDTree(b).query(a)[0].mean() + cKDTree(a).query(b)[0].mean())

        vert, ch, io = [], [], []
        for i, V in enumerate(V_all):
            vert.append(float(np.linalg.norm(V - self.V_true[i], axis=1).mean() / self.height))
            ch.append(float(cham(self._lines(V), self.true_lines[i])))
            io.append(float(iou(self._mask(V), self.true_mask[i])))
        k = list(self.frames).index(self.te)
        te_err = np.linalg.norm(V_all[k] - self.V_true[k], axis=1) / self.height
        return {
            "vertex_te": vert[k],
            "vertex_range": float(np.mean(vert)),
            "chamfer_te": ch[k],
            "chamfer_range": float(np.mean(ch)),
            "iou_te": io[k],
            "iou_range": float(np.mean(io)),
            "overlap_vertices": int(self.overlap.sum()),
            "vertex_te_overlap": float(te_err[self.overlap].mean()) if self.overlap.any() else float("nan"),
        }


def cases(quick: bool):
    """(character name, camera name, te fraction) of every case run."""
    if quick:
        return [("creature", "auto", 0.4), ("CesiumMan", "auto+50°", 0.4)]
    return [(c, cam, f) for c in CHARACTERS for cam in CAMERA_YAWS for f in (0.4, 0.6)]


def run_case(name: str, cam_name: str, frac: float, loaded: dict, step: int) -> dict:
    from drawover.demo.ground_truth import make_case
    from drawover.geometry.mesh import weld_by_position
    from drawover.rig.skinning import pose_clip
    from drawover.shot import PoseEdit
    from drawover.stylize.pipeline import stylize, stylized_vertices
    from drawover.view.sequence import clip_camera

    if name not in loaded:
        c, clip, joints = load(name)
        cam0 = clip_camera(c, clip, "auto", *SIZE)
        V = pose_clip(c, clip, np.arange(0, clip.n_frames, max(1, clip.n_frames // 12)))
        loaded[name] = (c, clip, joints, cam0, V, weld_by_position(c.mesh.positions))
    c, clip, joints, cam0, Vclip, weld = loaded[name]
    cam = turned_camera(cam0, Vclip, CAMERA_YAWS[cam_name])
    T = clip.n_frames
    te = int(round(frac * (T - 1)))
    room = min(8, te, T - 1 - te)
    case = make_case(c, clip, cam, te, room, room, joints, n_anchors=16)
    ex = case.shot.examples[0]
    seed = zlib.crc32(f"{name}/{cam_name}/{frac}".encode())
    pairs = drawn_pairs(ex.pairs, seed)
    frames = np.unique(np.concatenate([np.arange(te - room, te + room + 1, step), [te]]))
    metrics = Metrics(c, case, frames, te, weld)
    out = {
        "character": name,
        "camera": cam_name,
        "te": te,
        "range": [te - room, te + room],
        "pairs_given": len(pairs),
        "pairs_made": len(ex.pairs),
        "vertices": c.mesh.n_vertices,
        "height": case.height,
    }

    def shot_with(**kw):
        e = dataclasses.replace(ex, **{k: v for k, v in kw.items() if k != "layers"})
        return dataclasses.replace(case.shot, examples=(e,), layers=kw.get("layers", case.shot.layers))

    def solve(shot):
        res = stylize(shot, c, clip, cam)
        return res, res.reports[0]

    conds = {}
    res_ml, rep = solve(shot_with(pairs=pairs))
    V_ml = stylized_vertices(c, res_ml, frames)
    conds["multi-layer"] = {**metrics.evaluate(V_ml), "foldovers": rep.foldovers, "residual_px": rep.residual_px_mean}
    res, rep = solve(shot_with(pairs=pairs, layers="single"))
    conds["single-layer"] = {
        **metrics.evaluate(stylized_vertices(c, res, frames)),
        "foldovers": rep.foldovers,
        "residual_px": rep.residual_px_mean,
    }
    res, rep = solve(shot_with(pairs=pairs, pose=PoseEdit()))
    conds["no motion edit"] = {
        **metrics.evaluate(stylized_vertices(c, res, frames)),
        "foldovers": rep.foldovers,
        "residual_px": rep.residual_px_mean,
    }
    V_tr = tr_inverse_transpose_vertices(c, res_ml, frames)
    d = metrics.evaluate(V_tr)
    d["diff_from_T_range"] = float(np.mean(np.linalg.norm(V_tr - V_ml, axis=2)) / case.height)
    d["foldovers"] = conds["multi-layer"]["foldovers"]
    d["residual_px"] = conds["multi-layer"]["residual_px"]
    conds["T^R = (T^-1)^T"] = d
    for n in (4, 8, 16):
        res, rep = solve(shot_with(pairs=(), anchors=ex.anchors[:n]))
        conds[f"{n} anchors"] = {
            **metrics.evaluate(stylized_vertices(c, res, frames)),
            "foldovers": rep.foldovers,
            "residual_px": rep.residual_px_mean,
        }
    if cam_name in AUTO_CAMERAS:
        conds.update(auto_conditions(c, case, pairs, seed, metrics, frames, shot_with, solve))
    out["conditions"] = conds
    return out


def auto_conditions(character, case, pairs, seed: int, metrics: Metrics, frames, shot_with, solve) -> dict:
    """The automatic rows (see the module docstring) on one case: ``{condition: metrics or {"refused": why}}``."""
    import tempfile
    import time

    from drawover.demo.ground_truth import case_drawing, drawing_anchors
    from drawover.errors import DrawoverError
    from drawover.stylize.pipeline import stylized_vertices

    drawing = case_drawing(character, case, seed=seed % 2**31)
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        png = drawing.write(tmp, "drawing")["png"]
        shots = {
            "auto pose": shot_with(pairs=pairs, pose="auto", drawing=png),
            "auto anchors": shot_with(pairs=(), anchors="auto", drawing=png),
            "auto pose + auto anchors": shot_with(pairs=(), anchors="auto", pose="auto", drawing=png),
            "auto pose + 4 anchors": shot_with(pairs=(), anchors=drawing_anchors(character, case, drawing, 4),
                                               pose="auto", drawing=png),
            "4 anchors on the drawing": shot_with(pairs=(), anchors=drawing_anchors(character, case, drawing, 4),
                                                  drawing=png),
        }  # fmt: skip
        for cond, shot in shots.items():
            t0 = time.perf_counter()
            try:
                res, rep = solve(shot)
            except DrawoverError as exc:  # the pose fit's "could not fit" (SolverError), or a shot it makes invalid
                out[cond] = {"refused": str(exc), "seconds": time.perf_counter() - t0}
                continue
            out[cond] = {
                **metrics.evaluate(stylized_vertices(character, res, frames)),
                "foldovers": rep.foldovers,
                "residual_px": rep.residual_px_mean,
                "seconds": time.perf_counter() - t0,
            }
    return out


def run(quick: bool, log=print) -> dict:
    loaded: dict = {}
    results, failures, skipped = [], [], []
    step = 4 if quick else 2
    for name, cam_name, frac in cases(quick):
        if CHARACTERS[name][0] is not None and not (ASSETS / CHARACTERS[name][0]).is_file():
            skipped.append(
                {"case": f"{name}/{cam_name}/{frac}", "why": f"asset missing: {ASSETS / CHARACTERS[name][0]}"}
            )
            continue
        try:
            r = run_case(name, cam_name, frac, loaded, step)
            results.append(r)
            log(
                f"  quality {name} / {cam_name} / te={r['te']}: ml {r['conditions']['multi-layer']['vertex_range']:.4f}"
                f" single {r['conditions']['single-layer']['vertex_range']:.4f}"
            )
        except Exception as exc:  # noqa: BLE001 - one broken case must not hide the others
            failures.append({"case": f"{name}/{cam_name}/{frac}", "error": failure(exc)})
            log(f"  quality {name} / {cam_name} / {frac}: FAILED {failure(exc)}")
    import datetime

    return {"cases": results, "failures": failures, "skipped": skipped, "summary": summarize(results),
            "date": datetime.datetime.now().strftime("%Y-%m-%d %H:%M")}  # fmt: skip


CONDITIONS = ("multi-layer", "single-layer", "no motion edit", "T^R = (T^-1)^T", "4 anchors", "8 anchors", "16 anchors")
AUTO_CONDITIONS = ("auto pose", "auto anchors", "auto pose + auto anchors", "auto pose + 4 anchors",
                   "4 anchors on the drawing")
METRICS = ("vertex_te", "vertex_range", "chamfer_te", "chamfer_range", "iou_te", "iou_range", "foldovers")


def summarize(results: list[dict]) -> dict:
    out: dict = {"conditions": {}}
    for cond in CONDITIONS + AUTO_CONDITIONS:
        ran = [r["conditions"][cond] for r in results if cond in r["conditions"]]
        vals = [v for v in ran if "refused" not in v]
        if not ran:
            continue
        nan = float("nan")
        s = {m: float(np.median([v[m] for v in vals])) if vals else nan for m in METRICS if m != "foldovers"}
        s["foldovers_total"] = int(sum(v["foldovers"] for v in vals))
        s["cases_with_foldovers"] = int(sum(v["foldovers"] > 0 for v in vals))
        s["n"] = len(vals)
        s["refused"] = len(ran) - len(vals)
        if any("seconds" in v for v in ran):
            s["seconds"] = float(np.median([v["seconds"] for v in ran]))
        out["conditions"][cond] = s
    overlap = [r for r in results if r["conditions"]["multi-layer"]["overlap_vertices"] >= 20]
    wins = []
    for r in overlap:
        ml, sl = r["conditions"]["multi-layer"], r["conditions"]["single-layer"]
        wins.append(bool(ml["vertex_te_overlap"] < sl["vertex_te_overlap"] and ml["foldovers"] <= sl["foldovers"]))
    err_wins = [
        r["conditions"]["multi-layer"]["vertex_te_overlap"] < r["conditions"]["single-layer"]["vertex_te_overlap"]
        for r in overlap
    ]
    fold_ok = [
        r["conditions"]["multi-layer"]["foldovers"] <= r["conditions"]["single-layer"]["foldovers"] for r in overlap
    ]
    out["overlap_error_wins"] = int(sum(err_wins))
    out["overlap_foldover_no_worse"] = int(sum(fold_ok))
    out["overlap_cases"] = len(overlap)
    out["overlap_wins"] = int(sum(wins))
    out["overlap_ml_err"] = (
        float(np.median([r["conditions"]["multi-layer"]["vertex_te_overlap"] for r in overlap]))
        if overlap
        else float("nan")
    )  # noqa: E501
    out["overlap_sl_err"] = (
        float(np.median([r["conditions"]["single-layer"]["vertex_te_overlap"] for r in overlap]))
        if overlap
        else float("nan")
    )  # noqa: E501
    out["overlap_lost"] = [
        f"{r['character']}/{r['camera']}/te={r['te']}" for r, w in zip(overlap, wins, strict=True) if not w
    ]  # noqa: E501
    tr = [r["conditions"]["T^R = (T^-1)^T"]["diff_from_T_range"] for r in results]
    out["tr_diff_median"] = float(np.median(tr)) if tr else float("nan")
    out["tr_diff_max"] = float(np.max(tr)) if tr else float("nan")
    return out
