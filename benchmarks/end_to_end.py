"""End to end, each run in a fresh Python process (imports and numba's cache loads included).

* ``drawover demo --out TMP --no-progress`` (the issue's first figure: <= 60 s on this machine);
* ``drawover stylize SHOT --out TMP --no-progress`` on CesiumMan with two overlapping examples (frames 20
  and 26, a pose edit on the left arm at 20, 15 anchors each drawn a few pixels off, blank drawings), the
  shot of ``tests/stylize/test_run.py`` at 640x480, written into a temporary folder.

Wall time of the process, and stage by stage from the ``timings_s`` of its ``report.json``.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks._util import Row, failure, spread

SECTION = "5. end to end"
ASSETS = Path(__file__).resolve().parents[1].parent / "shared" / "assets"


def _cesium_shot(folder: Path, width: int, height: int) -> Path:
    from PIL import Image

    from drawover.io.load import load_character
    from drawover.rig.skinning import pose_clip
    from drawover.view.camera import look_at_camera

    src = ASSETS / "CesiumMan" / "CesiumMan.glb"
    cam = {
        "eye": [0.6, 0.9, 3.2],
        "target": [0.0, 0.75, 0.0],
        "up": [0, 1, 0],
        "yfov_deg": 40,
        "width": width,
        "height": height,
    }
    character = load_character(src)
    clip = character.clip(0, 24)
    camera = look_at_camera(cam["eye"], cam["target"], cam["up"], cam["yfov_deg"], width, height)
    verts = np.arange(0, character.mesh.n_vertices, 97)[:30]
    s = width / 320.0

    def anchors(frame, vs, shift):
        xy = camera.project(pose_clip(character, clip, [frame])[0][vs])[0] + np.asarray(shift) * s
        return [{"vertex": int(v), "xy": [float(x), float(y)]} for v, (x, y) in zip(vs, xy, strict=True)]

    for name in ("d20.png", "d26.png"):
        Image.new("RGB", (width, height), "white").save(folder / name)
    shot = {
        "format": "drawover.shot/1",
        "character": {"path": str(src), "clip": 0},
        "fps": 24,
        "frames": [10, 36],
        "camera": cam,
        "examples": [
            {
                "frame": 20,
                "drawing": "d20.png",
                "before": 8,
                "after": 10,
                "pose": {"joints": {"Skeleton_arm_joint_L__4_": {"rotvec": [0, 0.3, 0.3]}}},
                "anchors": anchors(20, verts[:15], [4.0, -3.0]),
            },
            {
                "frame": 26,
                "drawing": "d26.png",
                "before": 9,
                "after": 8,
                "anchors": anchors(26, verts[15:], [-3.0, 2.0]),
            },
        ],
    }
    path = folder / "shot.json"
    path.write_text(json.dumps(shot))
    return path


def _run(args: list[str], out: Path) -> tuple[float, dict]:
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "drawover", *args], capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"exit {proc.returncode}: {proc.stderr.strip()[-300:]}")
    rep = json.loads((out / "report.json").read_text())
    return wall, rep.get("timings_s", {})


def _rows(name: str, walls: list[float], stages: list[dict], target: str, limit: float | None) -> list[Row]:
    w = np.array(walls) * 1e3
    row = Row(
        section=SECTION,
        name=name,
        unit="ms",
        value=float(np.median(w)),
        value_spread=spread(w),
        n=len(w),
        target=target,
    )
    if limit is not None:
        row.met = bool(np.median(walls) <= limit)
    keys = list(stages[0])
    med = {k: float(np.median([s.get(k, np.nan) for s in stages])) for k in keys}
    row.extra = {"stages_s": med}
    row.notes = "stages (s, from report.json): " + ", ".join(f"{k} {v:.2f}" for k, v in med.items())
    rows = [row]
    for k, v in med.items():
        vals = np.array([s.get(k, np.nan) for s in stages]) * 1e3
        rows.append(
            Row(
                section=SECTION,
                name=f"  {name.split(' (')[0]}: stage {k}",
                unit="ms",
                value=v * 1e3,
                value_spread=spread(vals),
                n=len(vals),
            )
        )
    return rows


def run(quick: bool) -> list[Row]:
    rows: list[Row] = []
    n_demo, n_cesium = (1, 1) if quick else (2, 3)
    size = (160, 120) if quick else (640, 480)
    demo_name = f"drawover demo, fresh process ({size[0]}x{size[1]})"
    try:
        walls, stages = [], []
        for _ in range(n_demo):
            with tempfile.TemporaryDirectory() as tmp:
                out = Path(tmp) / "demo"
                args = ["demo", "--out", str(out), "--no-progress", "--size", f"{size[0]}x{size[1]}"]
                w, st = _run(args, out)
                walls.append(w)
                stages.append(st)
        rows += _rows(demo_name, walls, stages, "<= 60 s" if not quick else "", 60.0 if not quick else None)
    except Exception as exc:  # noqa: BLE001
        rows.append(Row(section=SECTION, name=demo_name, status=f"failed: {failure(exc)}"))
    ces_name = f"CesiumMan shot, 2 examples, fresh process ({size[0]}x{size[1]}, 27 frames rendered)"
    if not (ASSETS / "CesiumMan" / "CesiumMan.glb").is_file():
        rows.append(Row(section=SECTION, name=ces_name, status=f"skipped: no {ASSETS / 'CesiumMan'}"))
        return rows
    try:
        walls, stages = [], []
        for _ in range(n_cesium):
            with tempfile.TemporaryDirectory() as tmp:
                shot = _cesium_shot(Path(tmp), *size)
                out = Path(tmp) / "out"
                w, st = _run(["stylize", str(shot), "--out", str(out), "--no-progress"], out)
                walls.append(w)
                stages.append(st)
        rows += _rows(ces_name, walls, stages, "", None)
    except Exception as exc:  # noqa: BLE001
        rows.append(Row(section=SECTION, name=ces_name, status=f"failed: {failure(exc)}"))
    return rows
