"""Editor round trips through the HTTP API: ``python benchmarks/bench_editor.py [--repeats N]``.

Builds the demo creature's shot at 640x480 in a temporary folder, opens it in the editor's app (FastAPI
TestClient: the same request handling as the browser gets, without the network), warms up, then times

* **anchor drag -> preview**: ``PATCH /api/examples/30/anchors/i`` (the drawing end moved, snapped to the
  ink) followed by ``GET /api/examples/30/preview.png?quick=1`` (one example's stylized frame at te,
  640x480, bent by the anchors and the traced curves that the drag did not touch), what the client shows
  at once. Target: median <= 150 ms. The full preview that replaces it (every curve between anchors traced
  again by the correspondence stage) is timed too.
* **pose drag re-render**: ``POST /api/examples/30/pose`` (a rotation, one gesture) followed by the frame
  the client shows while dragging, ``GET /api/frame.png?scale=0.5``. Target: median <= 60 ms. The
  full-size frame shown when the pointer is released is timed too (no target).
* the skeleton overlay (``GET /api/skeleton``) that the client fetches beside the frame.

``--traced`` drops the demo drawings' dense pairs first, so that (as for anchors placed by hand) the
correspondence stage traces the lines between the anchors. Every timed request does the real work: the
preview cache is cleared first and every pose is new. Prints
median / min / max milliseconds and the load average (these are wall-clock times on a shared machine).
Not a test.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np


def _demo(folder: Path) -> Path:
    from drawover.demo.creature import build_creature
    from drawover.demo.dance import dance_animation
    from drawover.demo.run import make_demo_shot
    from drawover.io.gltf_read import load_gltf
    from drawover.io.gltf_write import write_glb

    creature = build_creature()
    creature = dataclasses.replace(creature, animations=(dance_animation(creature.skeleton),))
    write_glb(creature, folder / "creature.glb")
    return make_demo_shot(load_gltf(folder / "creature.glb"), folder / "creature.glb", folder, (640, 480))


def _stats(name: str, ms: list[float], target: float | None = None) -> dict:
    a = np.asarray(ms)
    med = float(np.median(a))
    line = f"{name:<44} median {med:7.1f} ms   min {a.min():7.1f}   max {a.max():7.1f}   (n={len(a)})"
    if target is not None:
        line += f"   target <= {target:.0f} ms: {'met' if med <= target else 'MISSED'}"
    print(line)
    return {"name": name, "median_ms": med, "min_ms": float(a.min()), "max_ms": float(a.max()), "target_ms": target}


def main() -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--traced", action="store_true",
                    help="drop the demo drawings' dense pairs, so the correspondence stage traces the lines between "
                    "the anchors (what hand-placed anchors get)")  # fmt: skip
    args = ap.parse_args()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from fastapi.testclient import TestClient

    from drawover.editor.server import create_app
    from drawover.editor.session import Session

    with tempfile.TemporaryDirectory(prefix="bench_editor_") as tmp:
        shot = _demo(Path(tmp))
        if args.traced:  # the demo's drawings bring dense pairs (not traced); without them the anchors are
            data = json.loads(shot.read_text())
            for e in data["examples"]:
                e.pop("pairs", None)
            shot.write_text(json.dumps(data))
        session = Session(shot)
        client = TestClient(create_app(session))
        F = 30
        anchors = session.doc["examples"][0]["anchors"]

        def get(url: str) -> bytes:
            r = client.get(url)
            assert r.status_code == 200, r.text
            return r.content

        # warm up: numba compilation, the example frame's lines, ink map, caches per character
        get(f"/api/examples/{F}/preview.png")
        get(f"/api/frame.png?frame={F}&scale=0.5")
        get(f"/api/frame.png?frame={F}")
        get(f"/api/skeleton?frame={F}")
        client.post(f"/api/examples/{F}/pose", json={"op": "rotate", "joint": "neck", "angles": {"view": 0.01}})

        rng = np.random.default_rng(0)
        drag, preview_only, full = [], [], []
        for k in range(args.repeats):
            i = k % len(anchors)
            x, y = session.doc["examples"][0]["anchors"][i]["xy"]
            new = [float(np.clip(x + rng.uniform(-12, 12), 1, 639)), float(np.clip(y + rng.uniform(-12, 12), 1, 479))]
            session._previews.clear()
            t0 = time.perf_counter()
            r = client.patch(f"/api/examples/{F}/anchors/{i}", json={"xy": new, "gesture": f"bench-{k}"})
            assert r.status_code == 200, r.text
            t1 = time.perf_counter()
            get(f"/api/examples/{F}/preview.png?quick=1&v={session.version}")
            t2 = time.perf_counter()
            get(f"/api/examples/{F}/preview.png?v={session.version}")  # then every curve traced again
            t3 = time.perf_counter()
            drag.append(1000 * (t2 - t0))
            preview_only.append(1000 * (t2 - t1))
            full.append(1000 * (t3 - t2))

        pose, pose_full, skel = [], [], []
        for k in range(args.repeats):
            t0 = time.perf_counter()
            r = client.post(f"/api/examples/{F}/pose",
                            json={"op": "rotate", "joint": "upper_arm_L", "angles": {"view": 0.02 * (k + 1)},
                                  "gesture": "bench-pose"})  # fmt: skip
            assert r.status_code == 200, r.text
            get(f"/api/frame.png?frame={F}&scale=0.5&v={session.version}")
            t1 = time.perf_counter()
            get(f"/api/skeleton?frame={F}")
            t2 = time.perf_counter()
            get(f"/api/frame.png?frame={F}&v={session.version}")
            t3 = time.perf_counter()
            pose.append(1000 * (t1 - t0))
            skel.append(1000 * (t2 - t1))
            pose_full.append(1000 * (t3 - t2))
        session.close()

    kind = "anchors traced (pairs dropped)" if args.traced else "anchors + the demo's dense pairs (not traced)"
    print(f"demo creature, 640x480, {kind}, {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}")
    return [
        _stats("anchor drag -> preview.png?quick (640x480)", drag, 150.0),
        _stats("  of which GET preview.png?quick", preview_only),
        _stats("  then the full preview (all curves retraced)", full),
        _stats("pose drag -> frame.png (drag size 320x240)", pose, 60.0),
        _stats("  release: full-size frame.png (640x480)", pose_full),
        _stats("  skeleton overlay", skel),
    ]


if __name__ == "__main__":
    main()
