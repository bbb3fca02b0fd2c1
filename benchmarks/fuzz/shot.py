"""The ``shot`` fuzz kind: mutated shot files over real characters, opened and posed as ``drawover stylize`` does.

Seeds are valid shots over CesiumMan and the Fox (a look-at, an orthographic and an auto camera; examples with
pose edits, vertex and edge anchors, pairs; a drawing at the camera's size). Mutations: a field's value
replaced by a hostile one (null, a wrong type, negative, huge, a 5,000-digit integer, NaN/Infinity text, a deep
list, a long string, an odd path), a field deleted or an unknown one added, a key given twice, the text
truncated or a byte flipped, and paths pointed at folders, devices, pipes and files outside the shot's folder.
The target opens the shot (:func:`~drawover.shot.open_shot`), resolves its camera, eases the hand-made pose
edits in (``"auto"`` poses are left unfitted: the fit is numeric work on data already checked), and skins the
example frames.
"""

from __future__ import annotations

import copy
import json
import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from benchmarks.fuzz import ASSETS, Case

KIND = "shot"

_HOSTILE = (None, True, -1, 0, 2**31, 2**63, -(2**63), 1e308, -1e-308, 1e9 + 1, 0.5, "", "x", "auto", [], {},
            [0], [1, 2], [None, None, None], {"a": 1}, "🦊" * 300, "../" * 12 + "etc/passwd", "/dev/zero", ".",
            "pipe.png")  # fmt: skip
_TEXT_NUMBERS = ("NaN", "Infinity", "-Infinity", "1e400", "9" * 5000, "-0", "1" + "0" * 30)


def _seeds() -> list[dict]:
    cesium = str(ASSETS / "CesiumMan" / "CesiumMan.glb")
    fox = str(ASSETS / "Fox" / "Fox.glb")
    ex = {"frame": 10, "drawing": "d.png", "before": 4, "after": 5,
          "pose": {"joints": {"Skeleton_arm_joint_L__4_": {"rotvec": [0, 0, 0.4], "translation": [0, 0.01, 0]}},
                   "root_offset": [0, 0.02, 0]},
          "anchors": [{"vertex": 12, "xy": [100.0, 80.0]}, {"edge": [0, 1], "t": 0.3, "xy": [120.0, 90.5]}],
          "pairs": [{"vertex": 40, "xy": [60.0, 70.0]}]}  # fmt: skip
    look = {"eye": [0, 1, 4], "target": [0, 1, 0], "up": [0, 1, 0], "yfov_deg": 35, "width": 160, "height": 120}
    ortho = {"eye": [0, 1, 4], "target": [0, 1, 0], "ymag": 1.2, "width": 160, "height": 120}
    base = {"format": "drawover.shot/1", "fps": 24, "frames": [0, 20], "layers": "layered"}
    fox_ex = {**copy.deepcopy(ex), "pose": "auto", "anchors": "auto", "frame": 6}
    fox_ex.pop("pairs")
    return [
        {**base, "character": {"path": cesium, "clip": 0}, "camera": look, "examples": [ex]},
        {**base, "character": {"path": cesium}, "camera": ortho, "examples": [ex, {**ex, "frame": 18, "anchors": []}],
         "render": {"lines_only": True}},
        {**base, "character": {"path": fox, "clip": "Walk"}, "camera": {"auto": True, "width": 160, "height": 120},
         "frames": [0, 12], "examples": [fox_ex]},
    ]  # fmt: skip


def _paths(v, prefix=()) -> list[tuple]:
    """Every (path of keys/indices) into ``v``, the root excluded."""
    out = []
    if isinstance(v, dict):
        for k, x in v.items():
            out.append((*prefix, k))
            out.extend(_paths(x, (*prefix, k)))
    elif isinstance(v, list):
        for i, x in enumerate(v):
            out.append((*prefix, i))
            out.extend(_paths(x, (*prefix, i)))
    return out


def _parent(d, path):
    for k in path[:-1]:
        d = d[k]
    return d


def _mutate(rng: np.random.Generator, seed: dict) -> tuple[str, str]:
    """One mutation of a seed shot: (label, JSON text)."""
    d = copy.deepcopy(seed)
    paths = _paths(d)
    path = paths[int(rng.integers(len(paths)))]
    where = ".".join(map(str, path))
    op = int(rng.integers(10))
    par = _parent(d, path)
    nums = [p for p in paths if type(_parent(d, p)[p[-1]]) in (int, float)]
    if op >= 8 and nums:  # a plausible number: most of these shots read, and exercise the numeric stages
        path = nums[int(rng.integers(len(nums)))]
        par, old = _parent(d, path), _parent(d, path)[path[-1]]
        new = old * float(rng.choice([-1, 0, 0.5, 2, 10, 1000])) + float(rng.normal()) * (op - 8)
        par[path[-1]] = int(round(new)) if isinstance(old, int) else new
        return f"tweak {'.'.join(map(str, path))}={par[path[-1]]:.4g}", json.dumps(d)
    if op == 0 or op == 1:
        v = _HOSTILE[int(rng.integers(len(_HOSTILE)))]
        par[path[-1]] = v
        return f"set {where}={json.dumps(v)[:30]}", json.dumps(d)
    if op == 2:
        marker = "__NUMBER__"
        par[path[-1]] = marker
        num = _TEXT_NUMBERS[int(rng.integers(len(_TEXT_NUMBERS)))]
        return f"set {where}={num[:12]}", json.dumps(d).replace(f'"{marker}"', num)
    if op == 3:
        if isinstance(par, dict):
            del par[path[-1]]
        else:
            par.pop(path[-1])
        return f"delete {where}", json.dumps(d)
    if op == 4:
        depth = int(rng.choice([40, 500, 3000, 20000]))
        marker = "__DEEP__"
        par[path[-1]] = marker
        return f"nest {where} {depth} deep", json.dumps(d).replace(f'"{marker}"', "[" * depth + "]" * depth)
    if op == 5:
        n = int(rng.choice([1000, 100000]))
        par[path[-1]] = [par[path[-1]]] * n
        return f"repeat {where} x{n}", json.dumps(d)
    text = json.dumps(d)
    if op == 6:
        cut = int(rng.integers(len(text)))
        return f"truncate at {cut}", text[:cut]
    b = bytearray(text.encode())
    for _ in range(int(rng.integers(1, 4))):
        b[int(rng.integers(len(b)))] = int(rng.integers(256))
    return "flip bytes", b.decode("utf-8", "replace") if rng.random() < 0.5 else b.decode("latin-1")


def _drawing(w: int = 160, h: int = 120) -> bytes:
    import io

    from PIL import Image, ImageDraw

    im = Image.new("RGB", (w, h), "white")
    ImageDraw.Draw(im).line([(20, 20), (140, 100), (60, 110)], fill="black", width=3)
    buf = io.BytesIO()
    im.save(buf, "PNG")
    return buf.getvalue()


def cases(rng: np.random.Generator, n: int) -> Iterator[Case]:
    seeds = _seeds()
    png = _drawing()
    for _ in range(n):
        seed = seeds[int(rng.integers(len(seeds)))]
        label, text = _mutate(rng, seed)
        yield Case(label, text.encode("utf-8", "surrogatepass"), ".json", (("d.png", png),))


def target(case: Case, folder: Path) -> None:
    import dataclasses

    from drawover.rig.skinning import pose_clip
    from drawover.shot import PoseEdit, open_shot, resolve_camera
    from drawover.stylize.example_pose import edited_clip

    path = case.write(folder)
    if hasattr(os, "mkfifo"):
        os.mkfifo(folder / "pipe.png")  # a path a mutation may name: reading it must not block
    shot, character, clip = open_shot(path)
    camera = resolve_camera(shot, character, clip)
    unfitted = tuple(e if e.pose != "auto" else dataclasses.replace(e, pose=PoseEdit()) for e in shot.examples)
    edited = edited_clip(dataclasses.replace(shot, examples=unfitted), character, clip)
    frames = np.array(sorted({e.frame for e in shot.examples} | {shot.frames[0]}), dtype=np.int64)
    v = pose_clip(character, edited, frames)
    xy, depth = camera.project(v.reshape(-1, 3))
    if not np.isfinite(xy).all():  # a shot that reads must pose to finite pixels
        raise AssertionError(f"{np.count_nonzero(~np.isfinite(xy))} non-finite projected coordinates")
