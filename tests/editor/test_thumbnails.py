"""Thumbnails of a pose fit's depth alternatives (``GET /api/examples/{frame}/alternatives/{i}.png``)."""

from __future__ import annotations

import io
import json
import warnings

import numpy as np
import pytest
from PIL import Image

from drawover.editor.server import create_app
from drawover.editor.session import Session

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient


@pytest.fixture
def unposed_shot(fixed_camera_shot):
    """The demo shot cut to its first example (frame 30), pose reset, no anchors or pairs."""
    data = json.loads(fixed_camera_shot.read_text())
    e = data["examples"][0]
    e.update(pose={"joints": {}, "root_offset": [0, 0, 0]}, anchors=[])
    e.pop("pairs", None)
    data["examples"] = [e]
    fixed_camera_shot.write_text(json.dumps(data))
    return fixed_camera_shot


def rgb(png: bytes) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(np.int16)


def find(small: np.ndarray, big: np.ndarray) -> tuple[int, int] | None:
    """Where ``small`` lies in ``big`` pixel for pixel (row, col), or None."""
    h, w = small.shape[:2]
    for r in range(big.shape[0] - h + 1):
        for c in range(big.shape[1] - w + 1):
            if np.array_equal(big[r : r + h, c : c + w], small):
                return r, c
    return None


def test_each_thumbnail_is_the_frame_as_that_alternative_would_leave_it(unposed_shot, partial_fit):
    s = Session(unposed_shot)
    with TestClient(create_app(s)) as c:
        assert c.post("/api/examples/30/pose", json={"op": "fit"}).status_code == 200
        doc, version = json.dumps(s.doc, sort_keys=True), s.version
        fitted = rgb(c.get("/api/frame.png?frame=30&scale=0.5&download=1").content)
        thumbs = []
        for i in (0, 1):
            r = c.get(f"/api/examples/30/alternatives/{i}.png?scale=0.5")
            assert r.status_code == 200 and r.headers["content-type"] == "image/png", r.text
            thumbs.append(rgb(r.content))
        assert json.dumps(s.doc, sort_keys=True) == doc and s.version == version  # showing applies nothing
        assert thumbs[0].shape == thumbs[1].shape  # one box for all, to compare them side by side
        assert thumbs[0].shape[0] < fitted.shape[0] or thumbs[0].shape[1] < fitted.shape[1]  # cropped
        assert not np.array_equal(thumbs[0], thumbs[1])
        for i, thumb in enumerate(thumbs):
            assert c.post("/api/examples/30/pose", json={"op": "alternative", "index": i}).status_code == 200
            applied = rgb(c.get("/api/frame.png?frame=30&scale=0.5&download=1").content)
            at = find(thumb, applied)
            assert at is not None, f"thumbnail {i} is not a crop of the frame with alternative {i} applied"
            r0, c0 = at
            h, w = thumb.shape[:2]
            for pose in (applied, fitted):  # the box holds the whole character in this pose and in the fit's
                outside = pose.copy()
                outside[r0 : r0 + h, c0 : c0 + w] = 255
                assert (outside >= 250).all()
            assert find(thumb, fitted) is None  # it shows the alternative, not the pose on screen
            assert c.post("/api/undo").status_code == 200
    s.close()


def test_thumbnails_refuse_a_stale_fit_a_bad_index_and_a_bad_scale(unposed_shot, partial_fit):
    s = Session(unposed_shot)
    with TestClient(create_app(s)) as c:
        r = c.get("/api/examples/30/alternatives/0.png")
        assert r.status_code == 409 and "press fit pose" in r.json()["error"].lower()
        assert c.post("/api/examples/30/pose", json={"op": "fit"}).status_code == 200
        r = c.get("/api/examples/30/alternatives/2.png")
        assert r.status_code == 422 and "found 2 depth alternative(s); give 0 to 1" in r.json()["error"]
        r = c.get("/api/examples/30/alternatives/0.png?scale=3")
        assert r.status_code == 400 and "between 0.2 and 1" in r.json()["error"]
        assert c.get("/api/examples/31/alternatives/0.png").status_code == 404
        c.post("/api/examples/30/pose", json={"op": "rotate", "joint": "foot_L", "angles": {"view": 0.2}})
        assert c.get("/api/examples/30/alternatives/0.png").status_code == 409
        c.post("/api/undo")  # back to the fit's pose: its alternatives apply again
        assert c.get("/api/examples/30/alternatives/0.png").status_code == 200
    s.close()
