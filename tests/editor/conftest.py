"""Fixtures of the editor tests: the demo shot (creature, two drawings) built once, copied per test."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

SIZE = (320, 240)


@pytest.fixture(scope="session")
def demo_source(tmp_path_factory) -> Path:
    """A folder with ``creature.glb``, ``shot.json`` and ``drawings/`` as ``drawover demo`` makes them (320x240)."""
    from drawover.demo.creature import build_creature
    from drawover.demo.dance import dance_animation
    from drawover.demo.run import make_demo_shot
    from drawover.io.gltf_read import load_gltf
    from drawover.io.gltf_write import write_glb

    out = tmp_path_factory.mktemp("demo_source")
    creature = build_creature()
    creature = dataclasses.replace(creature, animations=(dance_animation(creature.skeleton),))
    write_glb(creature, out / "creature.glb")
    make_demo_shot(load_gltf(out / "creature.glb"), out / "creature.glb", out, SIZE)
    return out


@pytest.fixture
def demo_shot(tmp_path, demo_source) -> Path:
    """A fresh copy of the demo shot folder; returns the shot file."""
    folder = tmp_path / "shot"
    shutil.copytree(demo_source, folder)
    return folder / "shot.json"


@pytest.fixture
def fixed_camera_shot(demo_shot) -> Path:
    """The demo shot with its automatic camera written out as the same look-at camera (opens faster)."""
    from drawover.io.shot import open_shot, resolve_camera

    shot, character, clip = open_shot(demo_shot, check_drawings=False)
    cam = resolve_camera(shot, character, clip)
    T = cam.T_world_camera
    data = json.loads(demo_shot.read_text())
    yfov = float(np.degrees(2 * np.arctan((cam.height / 2) / cam.fy)))
    data["camera"] = {"eye": T[:3, 3].tolist(), "target": (T[:3, 3] - T[:3, 2]).tolist(), "up": T[:3, 1].tolist(),
                      "yfov_deg": yfov, "width": cam.width, "height": cam.height}  # fmt: skip
    demo_shot.write_text(json.dumps(data))
    return demo_shot
