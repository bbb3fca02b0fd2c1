"""``drawover info``: joints, clips and vertex counts of a character file."""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["add_parser", "run"]


def add_parser(sub) -> None:
    info = sub.add_parser("info", help="print joints, clips and vertex counts of a character file")
    info.add_argument("input", type=Path, help=".glb, .gltf or .bvh file")


def run(args: argparse.Namespace) -> int:
    from drawover.io.load import load_character

    c = load_character(args.input)
    m, s = c.mesh, c.skeleton
    print(f"{c.source_label}")
    kind = "generated body" if c.generated_body else f"{len(m.parts)} part(s)"
    print(f"  mesh: {m.n_vertices} vertices, {m.n_faces} triangles, {kind}, {m.n_morph} morph target(s)")
    joints = s.joint_indices
    print(f"  skeleton: {len(joints)} joints ({s.n_nodes} nodes)")
    for j in joints:
        depth = 0
        p = s.parents[j]
        while p >= 0:
            depth += 1
            p = s.parents[p]
        print(f"    {'  ' * min(depth, 12)}{s.names[j]}")
    print(f"  clips: {len(c.animations)}")
    for i, a in enumerate(c.animations):
        print(f"    [{i}] {a.name}: {a.duration:.3f} s ({a.start:.3f} .. {a.end:.3f}), {len(a.channels)} channels")
    if c.cameras:
        print(f"  cameras: {', '.join(cam.name for cam in c.cameras)}")
    return 0
