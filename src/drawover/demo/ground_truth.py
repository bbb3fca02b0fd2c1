"""Ground-truth stylization cases: a known pose offset plus a known image-plane displacement.

A case says exactly what the animator "drew": at the example frame the character takes a known pose
offset, and every vertex then moves by a known smooth image-space field ``f(p)`` (pixels, evaluated at
the vertex's projection) lifted onto the image plane. Because the truth is itself one bind-space offset
carried by the skin, the truth at every frame is LBS of ``v_hat + alpha(t) d_true`` with the edited clip,
which is what a perfect pipeline reproduces. Correspondences are points of the visible lines of the
edited pose paired with their true image positions.

Tests, the demo and the quality table all build their cases here.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from drawover.geometry.mesh import weld_by_position
from drawover.geometry.sampling import farthest_point_order
from drawover.rig.character import Character
from drawover.rig.clip import Clip
from drawover.rig.fk import forward_kinematics
from drawover.rig.skinning import morphed_positions
from drawover.shot import Anchor, CameraSpec, Example, JointOffset, PoseEdit, Shot
from drawover.stylize.assemble import example_weights
from drawover.stylize.example import shown_vertices
from drawover.stylize.example_pose import edited_clip
from drawover.stylize.interpret import disparity_to_world
from drawover.stylize.pipeline import stylized_vertices
from drawover.stylize.propagate import bind_space_offsets
from drawover.view.camera import Camera
from drawover.view.render import RenderStyle, render_buffers


@dataclass(frozen=True, eq=False)
class GroundTruthCase:
    """A stylization problem with a known answer.

    Attributes
    ----------
    shot : Shot
        One example with the true pose edit and true correspondences as ``pairs``.
    camera : Camera
    edited : Clip
        The clip with the true pose edit.
    offsets_true : (1, V, 3) float64
        The true bind-space offset.
    alpha : (T, 1) float64
    pairs_xy_true : (N, 2) float64
        True drawing positions of the correspondences (same as in the shot).
    target_xy : (V, 2) float64
        True image position of every vertex at the example frame.
    height : float
        Character height (world units) at the example frame, for relative errors.
    original : Clip or None
        The clip the case was made from (the unedited motion), for the "do nothing" baseline of
        :func:`range_errors`; None for a case built without it.
    """

    shot: Shot
    camera: Camera
    edited: Clip
    offsets_true: np.ndarray
    alpha: np.ndarray
    pairs_xy_true: np.ndarray
    target_xy: np.ndarray
    height: float
    original: Clip | None = None


def bulge_field(centre_xy: np.ndarray, radius_px: float, amplitude_px: float, shear_px: float = 0.0):
    """A smooth image-space displacement: a radial bulge plus a gentle horizontal shear.

    Returns ``f(p) -> (N, 2)`` pixels for ``p (N, 2)``.
    """
    c = np.asarray(centre_xy, dtype=np.float64)

    def f(p: np.ndarray) -> np.ndarray:
        d = p - c
        g = np.exp(-np.sum(d * d, axis=1) / (2.0 * radius_px**2))
        out = amplitude_px * g[:, None] * d / radius_px
        out[:, 0] += shear_px * g * (d[:, 1] / radius_px)
        return out

    return f


def make_case(
    character: Character,
    clip: Clip,
    camera: Camera,
    frame: int,
    before: int,
    after: int,
    joints: Mapping[str, tuple[float, float, float]],
    field=None,
    pair_spacing_px: float = 6.0,
    layers: str = "layered",
    pairs_on: str = "lines",
    n_anchors: int = 16,
    shot_path: Path = Path("ground_truth.shot.json"),
    root_offset: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> GroundTruthCase:
    """Build a ground-truth case.

    Parameters
    ----------
    character, clip, camera
    frame, before, after : int
        Example frame and range (clip frames).
    joints : mapping of joint name to rotation vector (radians, local frame)
        The true pose offset.
    field : callable ``(N, 2) -> (N, 2)`` or None
        True image-space displacement (pixels) as a function of the image position at the example
        frame; None gives a 12 px bulge (plus a 6 px shear) over the upper part of the character.
    pair_spacing_px : float
        Correspondences are taken along every visible line of the edited pose about this far apart.
    n_anchors : int
        Besides the dense pairs, this many line vertices spread over the image become anchors.
    pairs_on : {"lines", "vertices"}
        ``"lines"``: points anywhere on the lines (on a coarse mesh their truth, interpolated along a long
        edge, is not a smooth image field); ``"vertices"``: snapped to the nearer end vertex of each edge.
    root_offset : (3,) float
        World-space offset of the root joint at the example frame (world units; the shot's
        ``pose.root_offset``), eased in and out with the joint offsets. Default: none.
    """
    mesh = character.mesh
    root = tuple(float(x) for x in np.asarray(root_offset, dtype=np.float64).reshape(3))
    pose = PoseEdit(joints={n: JointOffset(rotvec=tuple(float(x) for x in v)) for n, v in joints.items()},
                    root_offset=root)  # fmt: skip
    n_frames = clip.n_frames
    example = Example(frame=frame, drawing=shot_path.parent / "truth.png", before=before, after=after, pose=pose)
    shot = Shot(
        path=shot_path,
        format="drawover.shot/1",
        character_path=character.source or Path("character.glb"),
        clip=clip.name,
        fps=clip.fps,
        frames=(0, n_frames - 1),
        camera=CameraSpec(kind="auto", width=camera.width, height=camera.height),
        examples=(example,),
        layers=layers,  # type: ignore[arg-type]
    )
    edited = edited_clip(shot, character, clip)
    G = forward_kinematics(character.skeleton, edited.frames(frame))[0]
    bind = morphed_positions(mesh, edited.morph_weights[frame : frame + 1])[0]
    V_te = shown_vertices(character, G, bind)
    p, _ = camera.project(V_te)
    if field is None:
        lo, hi = p.min(0), p.max(0)
        # like a redrawn head or chest: a bulge in the upper part of the character, fading out before the feet
        centre = np.array([0.5 * (lo[0] + hi[0]), lo[1] + 0.3 * (hi[1] - lo[1])])
        field = bulge_field(centre, 0.2 * float(np.max(hi - lo)), 12.0, 6.0)
    disp = field(p)
    M = disparity_to_world(camera, V_te, disp)
    d_true = bind_space_offsets(mesh, G, M)
    # correspondences: points along every visible line of the edited pose, paired with their truth
    fr = render_buffers(camera, V_te, mesh.faces, mesh.colors, RenderStyle(lines_only=True),
                        weld=weld_by_position(mesh.positions))  # fmt: skip
    seg, t, edge = fr.lines.segments, fr.lines.t, fr.lines.edge
    length = np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1)
    n = np.maximum(1, np.round(length / pair_spacing_px)).astype(np.int64)
    sid = np.repeat(np.arange(len(seg)), n)
    u = (np.arange(n.sum()) - (np.cumsum(n) - n)[sid] + 0.5) / n[sid]
    tt = t[sid, 0] + u * (t[sid, 1] - t[sid, 0])
    a, b = edge[sid, 0], edge[sid, 1]
    if pairs_on == "vertices":  # only line points that are mesh vertices: their truth is exact
        tt = np.where(tt < 0.5, 0.0, 1.0)
    P = (1 - tt)[:, None] * V_te[a] + tt[:, None] * V_te[b]
    Pm = (1 - tt)[:, None] * (V_te + M)[a] + tt[:, None] * (V_te + M)[b]
    xy_true = camera.project(Pm)[0]
    ok = np.all((xy_true >= 1) & (xy_true <= [camera.width - 1, camera.height - 1]), axis=1)
    ok &= np.all((camera.project(P)[0] >= 1) & (camera.project(P)[0] <= [camera.width - 1, camera.height - 1]), axis=1)
    if pairs_on == "vertices":
        vid = np.where(tt == 0.0, a, b)
        _, first = np.unique(vid, return_index=True)
        keep = first[ok[first]]
        pairs = tuple(Anchor(vertex=int(vid[i]), edge=None, t=0.0, xy=(float(xy_true[i, 0]), float(xy_true[i, 1])))
                      for i in keep)  # fmt: skip
    else:
        pairs = tuple(
            Anchor(
                vertex=None,
                edge=(int(a[i]), int(b[i])),
                t=float(tt[i]),
                xy=(float(xy_true[i, 0]), float(xy_true[i, 1])),
            )
            for i in np.flatnonzero(ok & (a != b))
        )
    anchors = _spread_vertex_anchors(camera, fr.lines, V_te, V_te + M, n_anchors)
    example = Example(frame=frame, drawing=example.drawing, before=before, after=after, pose=pose,
                      anchors=anchors, pairs=pairs)  # fmt: skip
    shot = Shot(**{**shot.__dict__, "examples": (example,)})
    alpha = example_weights(n_frames, [(frame, before, after)])
    height = float(np.ptp(V_te[:, 1]))
    return GroundTruthCase(
        shot=shot,
        camera=camera,
        edited=edited,
        offsets_true=d_true[None],
        alpha=alpha,
        pairs_xy_true=np.array([q.xy for q in pairs]).reshape(-1, 2),
        target_xy=camera.project(V_te + M)[0],
        height=height,
        original=clip,
    )


def _spread_vertex_anchors(camera: Camera, lines, V_te, V_true, n: int) -> tuple[Anchor, ...]:
    """``n`` visible line vertices far apart in the image (farthest-point order), anchored at their truth."""
    ends = np.concatenate([lines.t[:, 0], lines.t[:, 1]])
    edge = np.concatenate([lines.edge, lines.edge])
    at = (ends < 1e-9) | (ends > 1 - 1e-9)
    vid = np.unique(np.where(ends < 0.5, edge[:, 0], edge[:, 1])[at])
    if len(vid) == 0 or n <= 0:
        return ()
    xy_now = camera.project(V_te[vid])[0]
    xy_true = camera.project(V_true[vid])[0]
    inside = np.all((xy_true >= 1) & (xy_true <= [camera.width - 1, camera.height - 1]), axis=1)
    vid, xy_now, xy_true = vid[inside], xy_now[inside], xy_true[inside]
    chosen = farthest_point_order(xy_now, n)
    return tuple(Anchor(vertex=int(vid[k]), edge=None, t=0.0, xy=(float(xy_true[k, 0]), float(xy_true[k, 1])))
                 for k in chosen)  # fmt: skip


def truth_vertices(character: Character, case: GroundTruthCase, frames: np.ndarray) -> np.ndarray:
    """The true stylized vertices at clip ``frames``. ``(T',) -> (T', V, 3)``."""
    from drawover.stylize.pipeline import StylizeResult

    fake = StylizeResult(case.edited, case.edited, case.camera, case.offsets_true, case.alpha,
                         np.arange(case.edited.n_frames), ())  # fmt: skip
    return stylized_vertices(character, fake, frames)


# --------------------------------------------------------------------------------------------------
# Cases as an animator would hand them over: a drawing file and a few anchors
# --------------------------------------------------------------------------------------------------


def case_frames(character: Character, case: GroundTruthCase) -> tuple[np.ndarray, np.ndarray]:
    """The example frame as the pose edit shows it and as the truth has it. ``-> (V, 3), (V, 3)``.

    The first is what the pipeline warps (the edited pose at te); the second is the true stylized frame
    (the first plus the true image-plane displacement), from which a drawing is made.
    """
    te = case.shot.examples[0].frame
    G = forward_kinematics(character.skeleton, case.edited.frames(te))[0]
    bind = morphed_positions(character.mesh, case.edited.morph_weights[te : te + 1])[0]
    return shown_vertices(character, G, bind), truth_vertices(character, case, np.array([te]))[0]


def case_drawing(character: Character, case: GroundTruthCase, seed: int = 0, style=None):
    """A :class:`~drawover.demo.drawing.SyntheticDrawing` of the case's true stylized frame."""
    from drawover.demo.drawing import DrawingStyle, synthetic_drawing

    _, V_true = case_frames(character, case)
    mesh = character.mesh
    return synthetic_drawing(case.camera, V_true, mesh.faces, mesh.colors, weld=weld_by_position(mesh.positions),
                             style=style or DrawingStyle(), seed=seed)  # fmt: skip


def true_drawing_xy(character: Character, case: GroundTruthCase, drawing, points) -> np.ndarray:
    """Where the drawing truly has mesh points (anchors or pairs) of the example frame. ``-> (N, 2)``.

    The point's position on the true stylized frame, projected, then moved by the drawing's wobble: the
    exact place the synthetic drawing put it.
    """
    from drawover.stylize.example_warp import mesh_points

    _, V_true = case_frames(character, case)
    return drawing.drawn_xy(case.camera.project(mesh_points(list(points), V_true))[0])


def _clickable(character: Character, case: GroundTruthCase, drawing, on_line_px: float,
               on_ink_px: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """The vertices :func:`drawing_anchors` may choose: ``(vertex (K,), drawn xy (K, 2), xy at te (K, 2))``."""
    from scipy.spatial import cKDTree

    V_te, V_true = case_frames(character, case)
    cam, mesh = case.camera, character.mesh
    fr = render_buffers(cam, V_te, mesh.faces, mesh.colors, RenderStyle(lines_only=True),
                        weld=weld_by_position(mesh.positions))  # fmt: skip
    chains = getattr(fr, "chains", None)
    if chains is not None:
        vid = np.unique(chains.vertex[chains.bary > 1e-9])
        seg = chains.segments()
    else:
        vid = np.unique(fr.lines.edge)
        seg = fr.lines.segments
    inked = np.flatnonzero(drawing.inked)
    if len(vid) == 0 or len(seg) == 0 or len(inked) == 0:
        return np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros((0, 2))
    xy_now, z_now = cam.project(V_te[vid])
    ok = _on_lines(seg, xy_now, z_now, on_line_px)
    vid, xy_now = vid[ok], xy_now[ok]
    xy_true, z_true = cam.project(V_true[vid])
    xy_draw = drawing.drawn_xy(xy_true)
    dist, k = cKDTree(drawing.xy[inked]).query(xy_draw)
    near = inked[k]
    s_xy, s_z = cam.project(drawing.mesh_points(V_true)[near])
    same = (np.linalg.norm(s_xy - xy_true, axis=1) <= on_ink_px) & (np.abs(s_z - z_true) <= 0.01 * case.height)
    ok = (dist <= on_ink_px) & same
    return vid[ok], xy_draw[ok], xy_now[ok]


def _on_lines(seg: np.ndarray, xy: np.ndarray, z: np.ndarray, on_line_px: float) -> np.ndarray:
    """Which points ``xy (K, 2)`` (depth ``z``) lie in front of the camera within ``on_line_px`` of the line
    segments ``seg (S, 2, 2)``. ``-> (K,) bool``"""
    from scipy.spatial import cKDTree

    from drawover.stylize.chamfer import segment_points

    if len(seg) == 0:
        return np.zeros(len(xy), bool)
    d_line, _ = cKDTree(segment_points(seg, 0.1)).query(xy)
    return (d_line <= on_line_px) & (z > 0)


def _anchors_at(vid: np.ndarray, xy: np.ndarray, chosen) -> tuple[Anchor, ...]:
    return tuple(Anchor(vertex=int(vid[k]), edge=None, t=0.0, xy=(float(xy[k, 0]), float(xy[k, 1]))) for k in chosen)


def drawing_anchors(
    character: Character, case: GroundTruthCase, drawing, n: int, on_line_px: float = 0.5, on_ink_px: float = 0.75
) -> tuple[Anchor, ...]:
    """``n`` anchors an animator would click: vertices on the visible lines at te, at their true ink.

    Candidates are mesh vertices (of the lines' supporting triangles) whose projection at te lies within
    ``on_line_px`` of a visible line of the edited pose (the renderer's lines, as the correspondence stage
    sees them) and whose true drawing position lies within ``on_ink_px`` of an inked centreline sample
    drawn from the same place of the true frame (its true mesh point projects within ``on_ink_px`` of
    the vertex's and lies at the same depth, to 1 % of the character's height): the click is on ink, on
    the right line. They are taken in farthest-point order over the image, so the first ``k`` anchors for
    ``n > k`` are the ``k`` anchors: sets for different ``n`` nest.

    Returns
    -------
    tuple of Anchor
        Vertex anchors with their true drawing positions.
    """
    vid, xy_draw, xy_now = _clickable(character, case, drawing, on_line_px, on_ink_px)
    if len(vid) == 0 or n <= 0:
        return ()
    return _anchors_at(vid, xy_draw, farthest_point_order(xy_now, n))


def corrective_anchors(
    character: Character, case: GroundTruthCase, drawing, V_fit: np.ndarray, n: int, apart: float = 0.15,
    on_line_px: float = 0.5, on_ink_px: float = 0.75
) -> tuple[Anchor, ...]:  # fmt: skip
    """``n`` anchors an animator would add where an automatic pose fit went wrong.

    Among the vertices :func:`drawing_anchors` may choose (on the visible lines at te, at their true ink) that are
    also on the visible lines of the fitted pose ``V_fit`` (within ``on_line_px``: where the animator can grab
    them), the one the fitted pose shows farthest from where the drawing has it, then the next farthest at least
    ``apart`` of the image diagonal from those already chosen (a second anchor goes on another part), and so on.

    Parameters
    ----------
    V_fit : (V, 3) float
        World vertices of the fitted pose at te.

    Returns
    -------
    tuple of Anchor
        Vertex anchors with their true drawing positions, the worst-placed part first.
    """
    vid, xy_draw, _ = _clickable(character, case, drawing, on_line_px, on_ink_px)
    if len(vid) == 0 or n <= 0:
        return ()
    from drawover.stylize.chamfer import visible_line_segments

    cam, mesh = case.camera, character.mesh
    xy_fit, z_fit = cam.project(V_fit[vid])
    err = np.linalg.norm(xy_fit - xy_draw, axis=1)
    # the animator grabs the point on a line the fitted pose shows, and drags it to where it is drawn
    seg = visible_line_segments(cam, V_fit, mesh.faces, weld=weld_by_position(mesh.positions))
    err[~(_on_lines(seg, xy_fit, z_fit, on_line_px) & np.isfinite(err))] = -1.0
    near = apart * float(np.hypot(cam.width, cam.height))
    chosen: list[int] = []
    for _ in range(min(n, len(vid))):
        k = int(np.argmax(err))
        if err[k] < 0:
            break
        chosen.append(k)
        err[k] = -1.0
        err[np.linalg.norm(xy_draw - xy_draw[k], axis=1) < near] = -1.0
    return _anchors_at(vid, xy_draw, chosen)


def anchored_shot(case: GroundTruthCase, drawing_path: Path, anchors) -> Shot:
    """The case's shot with only ``anchors`` (no dense pairs) and ``drawing_path`` as its drawing."""
    ex = case.shot.examples[0]
    example = Example(frame=ex.frame, drawing=Path(drawing_path), before=ex.before, after=ex.after, pose=ex.pose,
                      anchors=tuple(anchors), pairs=())  # fmt: skip
    return Shot(**{**case.shot.__dict__, "examples": (example,)})


def write_case(
    character: Character,
    case: GroundTruthCase,
    drawing,
    folder: Path,
    anchors,
    variant: str = "png",
) -> Path:
    """Write a case as an animator hands it over: drawing files, the character and a shot file.

    Parameters
    ----------
    character : Character
        When it has no source file (a procedural character) it is written to ``folder/character.glb``.
    case : GroundTruthCase
    drawing : SyntheticDrawing
        All four variants are written into ``folder/drawings`` (see
        :meth:`~drawover.demo.drawing.SyntheticDrawing.write`).
    folder : pathlib.Path
    anchors : sequence of Anchor
        The example's anchors; it gets no dense pairs, so the pipeline has to trace them from the ink.
    variant : {"png", "rgba", "scan", "svg"}
        Which drawing file the shot names.

    Returns
    -------
    pathlib.Path
        ``folder/shot.json``.
    """
    from drawover.shot import save_shot

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    files = drawing.write(folder / "drawings", f"f{case.shot.examples[0].frame:04d}")
    if variant not in files:
        raise ValueError(f"write_case: variant must be one of {sorted(files)}, got {variant!r}")
    char_path = character.source
    if char_path is None:
        from drawover.io.gltf_write import write_glb

        char_path = folder / "character.glb"
        write_glb(character, char_path)
    shot = anchored_shot(case, files[variant], anchors)
    shot_path = folder / "shot.json"
    shot = Shot(**{**shot.__dict__, "path": shot_path.resolve(), "character_path": Path(char_path).resolve()})
    save_shot(shot, shot_path)
    return shot_path


# --------------------------------------------------------------------------------------------------
# Judging a result in 3D: a witness camera, errors over the eased range, the unedited motion beside
# --------------------------------------------------------------------------------------------------


def witness_camera(camera: Camera, points: np.ndarray, angle_deg: float = 75.0, margin: float = 0.05) -> Camera:
    """The drawing's camera turned about the vertical axis through the character: a second view to judge depth.

    The camera orbits the vertical (+Y) line through the centre of ``points`` (the middle of their bounding box)
    by ``angle_deg``, counter-clockwise seen from above (a right-handed turn about +Y). Its image size,
    intrinsics and elevation stay, and the centre keeps its pixel. When ``points`` are the character's vertices
    and some would fall outside the image (or within ``margin`` of the half-size of its border), the turned
    camera then backs off along its own viewing axis until every one is inside; its intrinsics stay, so the
    character is seen a little smaller.

    Parameters
    ----------
    camera : Camera
        The drawing's camera.
    points : (3,) or (..., N, 3) float
        The character's centre, or its vertices (e.g. every pose of the eased range), world units.
    angle_deg : float
        The turn in degrees (the issue judges from 60–90° away). It is the angle between the horizontal parts
        of the two viewing directions; with the camera's elevation ``e`` the directions themselves are
        ``arccos(cos²e cos a + sin²e)`` apart.
    margin : float
        Share of each half-size kept free at the image border, in [0, 1).

    Returns
    -------
    Camera

    Raises
    ------
    ValueError
        On a non-finite angle, a margin outside [0, 1), ``points`` not of shape (3,) or (..., 3) or without a
        finite point, or an orthographic camera whose turned view cannot hold the points (backing off does
        not shrink an orthographic view).
    """
    P = np.asarray(points, dtype=np.float64)
    if P.ndim == 0 or P.shape[-1] != 3:
        raise ValueError(f"witness_camera: points must have shape (3,) or (..., 3), got {P.shape}")
    if not np.isfinite(angle_deg):
        raise ValueError(f"witness_camera: angle_deg must be finite, got {angle_deg}")
    if not 0.0 <= margin < 1.0:
        raise ValueError(f"witness_camera: margin must be in [0, 1), got {margin}")
    P = P.reshape(-1, 3)
    P = P[np.all(np.isfinite(P), axis=1)]
    if len(P) == 0:
        raise ValueError("witness_camera: points has no finite point")
    centre = 0.5 * (P.min(axis=0) + P.max(axis=0))
    a = np.radians(float(angle_deg))
    R = np.eye(4)
    R[[0, 0, 2, 2], [0, 2, 0, 2]] = [np.cos(a), np.sin(a), -np.sin(a), np.cos(a)]
    T, T_inv = np.eye(4), np.eye(4)
    T[:3, 3], T_inv[:3, 3] = centre, -centre
    turned = dataclasses.replace(camera, T_world_camera=T @ R @ T_inv @ camera.T_world_camera)
    back = _back_off(turned, P, margin)
    if back <= 0.0:
        return turned
    M = turned.T_world_camera.copy()
    M[:3, 3] += back * M[:3, 2]  # the camera's +Z is its back
    return dataclasses.replace(turned, T_world_camera=M)


def _back_off(camera: Camera, P: np.ndarray, margin: float) -> float:
    """How far ``camera`` must move back along its axis for every point ``P (N, 3)`` to lie in its image, at
    least ``margin`` of the half-size from the border, and in front of ``znear``. ``-> float`` (world units, >= 0)."""
    pc = camera.to_camera(P)
    x, y, depth = pc[:, 0], pc[:, 1], -pc[:, 2]
    W, H = camera.width, camera.height
    room_x = np.where(x >= 0, W - camera.cx, camera.cx) - 0.5 * margin * W  # pixels from the principal point
    room_y = np.where(y >= 0, camera.cy, H - camera.cy) - 0.5 * margin * H  # image y grows downwards
    if np.any(room_x <= 0) or np.any(room_y <= 0):
        raise ValueError(f"witness_camera: margin {margin} leaves no room beside the principal point")
    if camera.orthographic:
        if np.any(camera.fx * np.abs(x) > room_x) or np.any(camera.fy * np.abs(y) > room_y):
            raise ValueError("witness_camera: the turned orthographic view does not hold the points; "
                             "give a camera with a larger view (smaller fx, fy)")  # fmt: skip
        return max(0.0, float(np.max(camera.znear - depth)))
    need = np.maximum.reduce([camera.fx * np.abs(x) / room_x, camera.fy * np.abs(y) / room_y,
                              np.full_like(depth, 2.0 * camera.znear)])  # fmt: skip
    return max(0.0, float(np.max(need - depth)))


def range_frames(case: GroundTruthCase, step: int = 1) -> np.ndarray:
    """Frames of the case's eased range, ``te - before .. te + after`` every ``step``, te always included.
    ``-> (T',) int64`` clip frames, ascending."""
    if int(step) != step or step < 1:
        raise ValueError(f"range_frames: step must be a positive whole number, got {step}")
    ex = case.shot.examples[0]
    lo, hi = max(0, ex.frame - ex.before), min(case.edited.n_frames - 1, ex.frame + ex.after)
    return np.unique(np.r_[np.arange(lo, hi + 1, int(step)), ex.frame]).astype(np.int64)


@dataclass(frozen=True)
class RangeErrors:
    """How far a result is from a case's truth: in 3D over the eased range, from a witness camera, in the drawing.

    Attributes
    ----------
    vertex_range : float
        Mean over the frames of the mean vertex distance ``|v - v_true|`` (all vertices), as a fraction of the
        case's height.
    vertex_te : float
        The same at the example frame te.
    witness_range : float
        Mean over the frames of the mean symmetric chamfer distance (pixels) between the visible lines of the
        result and those of the truth, both seen from the witness camera (:mod:`drawover.stylize.chamfer`).
    witness_te : float
        The same at te.
    chamfer_te : float
        Mean symmetric chamfer distance (pixels) at te, from the drawing's camera, between the result's visible
        lines and the drawing's lines (its true stroke centrelines,
        :meth:`~drawover.demo.drawing.SyntheticDrawing.line_points`; the truth's visible lines when no drawing
        was given).
    unedited : RangeErrors or None
        The same numbers for the unedited motion (the case's original clip: no edit, no warp); None on the
        unedited motion's own errors.
    """

    vertex_range: float
    vertex_te: float
    witness_range: float
    witness_te: float
    chamfer_te: float
    unedited: RangeErrors | None = None

    METRICS = ("vertex_range", "vertex_te", "witness_range", "witness_te", "chamfer_te")

    def ratio(self, metric: str) -> float:
        """``metric`` (one of :attr:`METRICS`) over the unedited motion's: below 1 is closer to the truth than
        doing nothing. NaN without a baseline or when both are 0; inf when only the baseline is 0."""
        if metric not in self.METRICS:
            raise ValueError(f"RangeErrors.ratio: metric must be one of {self.METRICS}, got {metric!r}")
        if self.unedited is None:
            return float("nan")
        a, b = float(getattr(self, metric)), float(getattr(self.unedited, metric))
        if b == 0.0:
            return float("nan") if a == 0.0 else float("inf")
        return a / b

    def as_dict(self) -> dict:
        """The numbers, each metric's ratio (``<metric>_ratio``) and the unedited motion's (``"unedited"``)."""
        d: dict = {m: float(getattr(self, m)) for m in self.METRICS}
        if self.unedited is not None:
            d.update({f"{m}_ratio": self.ratio(m) for m in self.METRICS})
            d["unedited"] = self.unedited.as_dict()
        return d


@dataclass(frozen=True, eq=False)
class RangeTruth:
    """A case's truth as :func:`range_errors` compares with it: computed once, reused for every result.

    Attributes
    ----------
    frames : (T',) int64
        Clip frames compared (te among them).
    te_index : int
        Position of te in ``frames``.
    witness : Camera
    drawing_camera : Camera
    vertices : (T', V, 3) float64
        The true stylized vertices (:func:`truth_vertices`).
    witness_lines : tuple of (N_i, 2) float64
        Samples of the truth's visible lines seen from the witness, one array per frame.
    drawing_lines : (M, 2) float64
        The lines the result is compared with at te from the drawing's camera.
    height : float
    weld : (V,) int64
        :func:`~drawover.geometry.mesh.weld_by_position` of the bind mesh (as the renderer's lines use it).
    drawing : SyntheticDrawing or None
        The drawing ``drawing_lines`` come from.
    unedited : RangeErrors
        The unedited motion's errors against this truth.
    """

    frames: np.ndarray
    te_index: int
    witness: Camera
    drawing_camera: Camera
    vertices: np.ndarray
    witness_lines: tuple
    drawing_lines: np.ndarray
    height: float
    weld: np.ndarray
    drawing: object
    unedited: RangeErrors


def range_truth(character: Character, case: GroundTruthCase, frames: np.ndarray | None, witness: Camera,
                drawing=None) -> RangeTruth:  # fmt: skip
    """The truth of ``case`` at ``frames`` and the unedited motion's errors, for :func:`range_errors`.

    Parameters
    ----------
    character : Character
    case : GroundTruthCase
        Made by :func:`make_case` (it must carry its ``original`` clip).
    frames : (T',) int or None
        Clip frames to compare, te among them; None: every frame of the eased range (:func:`range_frames`).
    witness : Camera
        E.g. :func:`witness_camera` of the case's camera.
    drawing : SyntheticDrawing, optional
        The case's drawing (:func:`case_drawing`): the result at te is compared with its lines from the drawing's
        camera; without it, with the truth's visible lines.

    Returns
    -------
    RangeTruth
    """
    from drawover.rig.skinning import pose_clip
    from drawover.stylize.chamfer import segment_points, visible_line_segments

    if case.original is None:
        raise ValueError("range_truth: the case carries no original clip (make it with make_case)")
    frames = range_frames(case) if frames is None else np.asarray(frames, dtype=np.int64).reshape(-1)
    te = case.shot.examples[0].frame
    if len(frames) == 0 or frames.min() < 0 or frames.max() >= case.edited.n_frames:
        raise ValueError(f"range_truth: frames must be clip frames in [0, {case.edited.n_frames}), got {frames}")
    if te not in frames:
        raise ValueError(f"range_truth: frames must include the example frame {te}")
    weld = weld_by_position(character.mesh.positions)
    V_true = truth_vertices(character, case, frames)
    faces = character.mesh.faces
    lines = tuple(segment_points(visible_line_segments(witness, V, faces, weld=weld)) for V in V_true)
    k = int(np.flatnonzero(frames == te)[0])
    if drawing is None:
        drawn = segment_points(visible_line_segments(case.camera, V_true[k], faces, weld=weld))
    else:
        drawn = np.asarray(drawing.line_points(), dtype=np.float64)
    truth = RangeTruth(frames, k, witness, case.camera, V_true, lines, drawn, case.height, weld, drawing,
                       RangeErrors(*(np.nan,) * 5))  # fmt: skip
    unedited = _errors(character, truth, pose_clip(character, case.original, frames))
    return dataclasses.replace(truth, unedited=unedited)


def range_errors(
    character: Character,
    result_or_vertices,
    case: GroundTruthCase,
    frames: np.ndarray | None = None,
    witness: Camera | None = None,
    *,
    drawing=None,
    truth: RangeTruth | None = None,
) -> RangeErrors:
    """A result's errors against the case's truth over the eased range, with the unedited motion's beside.

    Parameters
    ----------
    character : Character
    result_or_vertices : StylizeResult or (T', V, 3) float
        The pipeline's result (its stylized vertices at ``frames`` are taken, exactly what the exported glTF
        shows), or world vertices at ``frames``.
    case : GroundTruthCase
    frames : (T',) int or None
        As for :func:`range_truth`; may be left out when ``truth`` is given.
    witness : Camera or None
        The witness camera; may be left out when ``truth`` is given.
    drawing : SyntheticDrawing, optional
        As for :func:`range_truth`.
    truth : RangeTruth, optional
        :func:`range_truth` of the same case, made once and reused for many results; ``frames``, ``witness`` and
        ``drawing``, where given, must be its own.

    Returns
    -------
    RangeErrors
        With the unedited motion's errors as ``unedited``, so ``ratio(...)`` is the result over doing nothing.
    """
    if truth is None:
        if witness is None:
            raise ValueError("range_errors: give the witness camera (or a RangeTruth)")
        truth = range_truth(character, case, frames, witness, drawing)
    elif ((frames is not None and not np.array_equal(np.asarray(frames).reshape(-1), truth.frames))
          or (witness is not None and witness is not truth.witness)
          or (drawing is not None and drawing is not truth.drawing)):  # fmt: skip
        raise ValueError("range_errors: frames, witness and drawing must be those the RangeTruth was made with")
    if hasattr(result_or_vertices, "offsets") and hasattr(result_or_vertices, "clip"):
        V = stylized_vertices(character, result_or_vertices, truth.frames)
    else:
        V = np.asarray(result_or_vertices, dtype=np.float64)
    if V.shape != truth.vertices.shape:
        raise ValueError(f"range_errors: vertices must have shape {truth.vertices.shape} (frames, V, 3), "
                         f"got {V.shape}")  # fmt: skip
    return dataclasses.replace(_errors(character, truth, V), unedited=truth.unedited)


def _errors(character: Character, truth: RangeTruth, V: np.ndarray) -> RangeErrors:
    """The five numbers of :class:`RangeErrors` for vertices ``V (T', V, 3)`` at ``truth.frames`` (no baseline)."""
    from drawover.stylize.chamfer import chamfer, segment_points, visible_line_segments

    faces, weld, k = character.mesh.faces, truth.weld, truth.te_index
    vert = np.linalg.norm(V - truth.vertices, axis=2).mean(axis=1) / truth.height  # (T',)
    wit = np.array([chamfer(segment_points(visible_line_segments(truth.witness, v, faces, weld=weld)), ref).symmetric
                    for v, ref in zip(V, truth.witness_lines, strict=True)])  # fmt: skip
    at_te = segment_points(visible_line_segments(truth.drawing_camera, V[k], faces, weld=weld))
    return RangeErrors(float(vert.mean()), float(vert[k]), float(wit.mean()), float(wit[k]),
                       float(chamfer(at_te, truth.drawing_lines).symmetric))  # fmt: skip
