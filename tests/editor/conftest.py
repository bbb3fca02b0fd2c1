"""Fixtures of the editor tests: the demo shot (creature, two drawings) built once, copied per test; the editor
served in a thread and a headless Chromium for the browser tests."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import shutil
import threading
import time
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
    from drawover.shot import open_shot, resolve_camera

    shot, character, clip = open_shot(demo_shot, check_drawings=False)
    cam = resolve_camera(shot, character, clip)
    T = cam.T_world_camera
    data = json.loads(demo_shot.read_text())
    yfov = float(np.degrees(2 * np.arctan((cam.height / 2) / cam.fy)))
    data["camera"] = {"eye": T[:3, 3].tolist(), "target": (T[:3, 3] - T[:3, 2]).tolist(), "up": T[:3, 1].tolist(),
                      "yfov_deg": yfov, "width": cam.width, "height": cam.height}  # fmt: skip
    demo_shot.write_text(json.dumps(data))
    return demo_shot


@pytest.fixture
def partial_fit(monkeypatch):
    """Pose fits answer a made-up partly fitted pose of the demo creature at once (``tests/_fake_fit.py``).

    The left leg is fitted, a drawn stroke by the left arm is not explained and a stray one is left out; two
    depth alternatives: the thigh flipped (and the character moved up a little), and the fit with no limb flipped.
    Returns ``(fit, calls)``: the PoseFit and the keywords of each call.
    """
    from drawover.stylize.pose_parts import PartFlag
    from tests._fake_fit import alternative, fake_pose_fit, patch_fit_pose

    flags = [PartFlag("unexplained", "forearm_L", (196.0, 92.0, 238.0, 131.0), 14.2, 61.0),
             PartFlag("stray", "head", (262.0, 14.0, 306.0, 34.0), 30.0, 44.0)]  # fmt: skip
    alternatives = [alternative("thigh_L", {"thigh_L": (-0.4, 0.1, 0.0), "shin_L": (0.0, 0.0, 0.3)},
                                root_offset=(0.0, 0.01, 0.0), residual_px=1.31, prior_cost=0.8),
                    alternative("(the local fit)", {"thigh_L": (0.35, 0.0, 0.0)}, residual_px=1.25,
                                prior_cost=0.9)]  # fmt: skip
    fit = fake_pose_fit({"thigh_L": (0.4, 0.0, 0.0), "shin_L": (0.0, 0.0, 0.3)}, flags, alternatives,
                        root_offset=(0.02, 0.0, 0.0))  # fmt: skip
    return fit, patch_fit_pose(monkeypatch, fit)


CHROMIUM = Path("/usr/bin/chromium")
FLAGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
         "--disable-component-update", "--disable-sync"]  # fmt: skip


@contextlib.contextmanager
def serving(session, token: str | None = None):
    """The editor app of ``session`` on a free port of 127.0.0.1, in a thread; yields ``(url, app)``.

    With ``token``, the app asks for it and answers only at that address, as ``drawover edit``'s does."""
    import uvicorn

    from drawover.editor.access import allowed_hosts
    from drawover.editor.server import create_app, free_port

    port = free_port()
    app = create_app(session, token, allowed_hosts("127.0.0.1", port) if token else None)
    srv = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    th = threading.Thread(target=srv.run, daemon=True)
    th.start()
    deadline = time.time() + 30
    while not srv.started and time.time() < deadline:
        time.sleep(0.05)
    try:
        yield f"http://127.0.0.1:{port}", app
    finally:
        srv.should_exit = True
        th.join(10)
        app.state.jobs.shutdown()


@pytest.fixture
def browser():
    """A headless Chromium (Debian's)."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), args=FLAGS, headless=True)
        yield b
        b.close()


@pytest.fixture(scope="module")
def chromium():
    """A headless Chromium (Debian's) shared by a test module's pages."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), args=FLAGS, headless=True)
        yield b
        b.close()
