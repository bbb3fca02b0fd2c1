"""``drawover demo``: build the creature and its dance, write it as glTF, render it."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

from drawover.demo.creature import build_creature
from drawover.demo.dance import dance_animation
from drawover.io.gltf_read import load_gltf
from drawover.io.gltf_write import write_glb
from drawover.view.render import RenderStyle
from drawover.view.sequence import clip_camera, render_sequence

DEMO_FPS = 24.0


def run_demo(out_dir: str | Path, size: tuple[int, int] = (640, 480), progress: bool = True) -> list[str]:
    """Write ``out_dir/creature.glb``, ``out_dir/frames/NNNN.png`` and ``out_dir/dance.mp4``.

    The frames are rendered from the written file read back through :func:`load_gltf`, so the demo
    shows exactly what another glTF viewer would get. Returns the lines to print.
    """
    t0 = time.perf_counter()
    out = Path(out_dir)
    creature = build_creature()
    creature = dataclasses.replace(creature, animations=(dance_animation(creature.skeleton),))
    glb = out / "creature.glb"
    write_glb(creature, glb)
    character = load_gltf(glb)
    clip = character.clip(0, DEMO_FPS)
    cam = clip_camera(character, clip, "auto", *size)
    res = render_sequence(character, clip, cam, out, style=RenderStyle(), video_name="dance.mp4", progress=progress)
    m = character.mesh
    return [
        f"wrote {glb} ({m.n_vertices} vertices, {int(character.skeleton.is_joint.sum())} joints, "
        f"clip {clip.name!r} {clip.duration:.2f} s)",
        f"wrote {len(res.frames)} frames to {out / 'frames'} and {res.video}",
        f"done in {time.perf_counter() - t0:.1f} s",
    ]
