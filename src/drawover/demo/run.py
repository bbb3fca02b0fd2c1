"""``drawover demo``: the whole pipeline on the demo creature, with no input files.

1. Build the creature and its 4-second dance; write ``DIR/creature.glb`` (a real glTF) and render the dance
   (``DIR/dance.mp4``, ``DIR/dance_frames/``) from the file read back.
2. Play the animator: at two frames, pose the creature the way the drawing should look (a big stretched
   kick, bent antennae) and draw its visible lines as wobbly ink (``DIR/drawings/``).
3. Write the shot an animator would have made (``DIR/shot.json``): a rough pose edit that gets close to
   each drawing, a dozen anchors on the character's lines that say where they belong in the drawing, and
   the dense ``pairs`` along every visible line that a tracing step would find (the demo knows them
   because it made the drawing; drawover's correspondence stage will find them from the ink).
4. Stylize it like ``drawover stylize``: ``DIR/stylized.glb``, ``DIR/frames/``, ``DIR/preview.mp4``,
   ``DIR/report.json``.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

from drawover.demo.creature import build_creature
from drawover.demo.dance import dance_animation
from drawover.demo.drawing import ink_drawing
from drawover.geometry.mesh import weld_by_position
from drawover.geometry.sampling import farthest_point_order
from drawover.io.gltf_read import load_gltf
from drawover.io.gltf_write import write_glb
from drawover.io.images import write_png
from drawover.rig.character import Character
from drawover.rig.clip import Clip
from drawover.rig.skinning import pose_clip
from drawover.shot import Anchor, CameraSpec, Example, JointOffset, PoseEdit, Shot, save_shot
from drawover.stylize.motion_edit import MotionEdit, apply_motion_edits, pose_offset
from drawover.stylize.run import run_shot
from drawover.view.camera import Camera
from drawover.view.render import RenderStyle, render_buffers
from drawover.view.sequence import clip_camera, render_sequence

DEMO_FPS = 24.0

# The drawings: (frame, before, after, true pose, the animator's rough pose edit). Rotation vectors in
# radians in each joint's local frame; "stretch" lengthens a bone (its child's local offset) by a factor.
EXAMPLES = (
    dict(
        frame=30, before=10, after=12,
        truth={"thigh_L": (-1.25, 0.0, 0.15), "shin_L": (-0.35, 0.0, 0.0), "foot_L": (0.5, 0.0, 0.0),
               "antenna1_L": (0.0, 0.0, -0.75), "antenna2_L": (0.0, 0.0, -0.6),
               "antenna1_R": (0.0, 0.0, 0.45), "antenna2_R": (0.0, 0.0, 0.5)},
        stretch={"shin_L": 1.35, "foot_L": 1.35},
        rough={"thigh_L": (-1.05, 0.0, 0.1), "antenna1_L": (0.0, 0.0, -0.55), "antenna1_R": (0.0, 0.0, 0.35)},
    ),
    dict(
        frame=70, before=12, after=10,
        truth={"thigh_R": (-1.15, 0.0, -0.2), "shin_R": (-0.25, 0.0, 0.0), "foot_R": (0.45, 0.0, 0.0),
               "antenna1_L": (0.0, 0.0, -0.5), "antenna2_L": (0.0, 0.0, -0.5),
               "antenna1_R": (0.0, 0.0, 0.7), "antenna2_R": (0.0, 0.0, 0.6)},
        stretch={"shin_R": 1.3, "foot_R": 1.3},
        rough={"thigh_R": (-0.95, 0.0, -0.15), "antenna1_R": (0.0, 0.0, 0.5)},
    ),
)  # fmt: skip


def _true_clip(character: Character, clip: Clip, ex: dict) -> Clip:
    """The clip posed exactly as the drawing at its frame (rotations plus stretched bones)."""
    sk = character.skeleton
    off = pose_offset(sk, clip, ex["frame"], {n: JointOffset(rotvec=v) for n, v in ex["truth"].items()})
    for name, factor in ex["stretch"].items():
        j = sk.index(name)
        off.translation[j] += (factor - 1.0) * sk.rest_translation[j]
    return apply_motion_edits(clip, [MotionEdit(ex["frame"], ex["before"], ex["after"], off)])


def _anchors(camera: Camera, shown: np.ndarray, target: np.ndarray, faces, colors, weld, n: int) -> tuple:
    """``n`` vertices of the shown frame's visible lines, spread out, paired with where the drawing has them.

    They favour the parts that differ from the drawing, as an animator fixes what is off.
    """
    lines = render_buffers(camera, shown, faces, colors, RenderStyle(lines_only=True), weld=weld).lines
    ends = np.concatenate([lines.t[:, 0], lines.t[:, 1]])
    edge = np.concatenate([lines.edge, lines.edge])
    vid = np.unique(np.where(ends < 0.5, edge[:, 0], edge[:, 1]))
    xy = camera.project(shown[vid])[0]
    to = camera.project(target[vid])[0]
    ok = np.all((to > 2) & (to < [camera.width - 2, camera.height - 2]), axis=1)
    vid, xy, to = vid[ok], xy[ok], to[ok]
    moved = np.linalg.norm(to - xy, axis=1)
    # farthest-point order in the image, with moved points counting as farther away
    score = 1.0 + moved / max(1.0, moved.max()) * 3.0
    chosen = farthest_point_order(xy, n, first=int(np.argmax(moved)), scale=score)
    return tuple(Anchor(vertex=int(vid[k]), edge=None, t=0.0, xy=(round(float(to[k, 0]), 2), round(float(to[k, 1]), 2)))
                 for k in chosen)  # fmt: skip


def _pairs(camera: Camera, shown: np.ndarray, target: np.ndarray, faces, colors, weld, spacing_px: float) -> tuple:
    """Points every ``spacing_px`` along the shown frame's visible lines, paired with their place in the drawing.

    This is the dense correspondence a tracing step would find (the next stage of drawover finds it from the
    ink); the demo knows it because it made the drawing.
    """
    lines = render_buffers(camera, shown, faces, colors, RenderStyle(lines_only=True), weld=weld).lines
    seg, t, edge = lines.segments, lines.t, lines.edge
    n = np.maximum(1, np.round(np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1) / spacing_px)).astype(np.int64)
    sid = np.repeat(np.arange(len(seg)), n)
    u = (np.arange(n.sum()) - (np.cumsum(n) - n)[sid] + 0.5) / n[sid]
    tt = t[sid, 0] + u * (t[sid, 1] - t[sid, 0])
    a, b = edge[sid, 0], edge[sid, 1]
    to = camera.project((1 - tt)[:, None] * target[a] + tt[:, None] * target[b])[0]
    ok = np.all((to > 2) & (to < [camera.width - 2, camera.height - 2]), axis=1) & (a != b)
    return tuple(Anchor(vertex=None, edge=(int(a[i]), int(b[i])), t=round(float(tt[i]), 4),
                        xy=(round(float(to[i, 0]), 2), round(float(to[i, 1]), 2)))
                 for i in np.flatnonzero(ok))  # fmt: skip


def make_demo_shot(character: Character, glb: Path, out: Path, size: tuple[int, int]) -> Path:
    """Draw the two example drawings and write ``out/shot.json``. Returns the shot path."""
    clip = character.clip(0, DEMO_FPS)
    camera = clip_camera(character, clip, "auto", *size)
    mesh = character.mesh
    weld = weld_by_position(mesh.positions)
    shot_path = out / "shot.json"
    examples = []
    for k, ex in enumerate(EXAMPLES):
        f = ex["frame"]
        target = pose_clip(character, _true_clip(character, clip, ex), [f])[0]
        drawing = out / "drawings" / f"f{f:04d}.png"
        write_png(drawing, ink_drawing(camera, target, mesh.faces, mesh.colors, weld=weld, seed=11 + k))
        rough = PoseEdit(joints={n: JointOffset(rotvec=v) for n, v in ex["rough"].items()})
        rough_clip = apply_motion_edits(clip, [MotionEdit(f, ex["before"], ex["after"],
                                        pose_offset(character.skeleton, clip, f, rough.joints))])  # fmt: skip
        shown = pose_clip(character, rough_clip, [f])[0]
        anchors = _anchors(camera, shown, target, mesh.faces, mesh.colors, weld, 12)
        pairs = _pairs(camera, shown, target, mesh.faces, mesh.colors, weld, 8.0)
        examples.append(Example(frame=f, drawing=drawing, before=ex["before"], after=ex["after"], pose=rough,
                                anchors=anchors, pairs=pairs))  # fmt: skip
    shot = Shot(
        path=shot_path,
        format="drawover.shot/1",
        character_path=glb,
        clip=clip.name,
        fps=DEMO_FPS,
        frames=(0, clip.n_frames - 1),
        camera=CameraSpec(kind="auto", width=size[0], height=size[1]),
        examples=tuple(examples),
    )
    save_shot(shot, shot_path)
    return shot_path


def run_demo(out_dir: str | Path, size: tuple[int, int] = (640, 480), progress: bool = True) -> list[str]:
    """Write the creature, its dance, two drawings, a shot and the stylized result into ``out_dir``.

    Returns the lines to print.
    """
    t0 = time.perf_counter()
    out = Path(out_dir)
    creature = build_creature()
    creature = dataclasses.replace(creature, animations=(dance_animation(creature.skeleton),))
    glb = out / "creature.glb"
    write_glb(creature, glb)
    character = load_gltf(glb)  # everything below uses the file, as a user's viewer would
    clip = character.clip(0, DEMO_FPS)
    cam = clip_camera(character, clip, "auto", *size)
    dance = render_sequence(character, clip, cam, out, style=RenderStyle(), video_name="dance.mp4",
                            progress=progress, frames_dir="dance_frames")  # fmt: skip
    shot_path = make_demo_shot(character, glb, out, size)
    res = run_shot(shot_path, out, progress=progress, whole_folder=False)  # beside the demo's own files
    m = character.mesh
    lines = [
        f"wrote {glb} ({m.n_vertices} vertices, {int(character.skeleton.is_joint.sum())} joints, "
        f"clip {clip.name!r} {clip.duration:.2f} s)",
        f"wrote {len(dance.frames)} frames to {out / 'dance_frames'} and {dance.video}",
        f"wrote {shot_path} and {len(EXAMPLES)} drawings in {out / 'drawings'}",
    ]
    for rep in res.result.reports:
        lines.append(f"  example at frame {rep.frame}: {rep.anchors} anchors, residual {rep.residual_px_mean:.2f} px "
                     f"mean (was {rep.residual_before_px_mean:.1f} px before the warp)")  # fmt: skip
    lines += [
        f"wrote {res.glb}, {len(res.frames)} frames to {out / 'frames'}, {res.preview} and {res.report}",
        f"done in {time.perf_counter() - t0:.1f} s",
    ]
    return lines
