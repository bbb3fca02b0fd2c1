"""The editor's HTTP API, endpoint by endpoint, with the bad requests it must refuse (FastAPI TestClient)."""

from __future__ import annotations

import hashlib
import io
import json
import warnings

import numpy as np
import pytest
from PIL import Image

from drawover.editor.server import create_app
from drawover.editor.session import Session
from drawover.io.gltf_read import load_gltf
from drawover.shot import load_shot, open_shot

with warnings.catch_warnings():
    warnings.simplefilter("ignore")  # starlette's note about httpx2
    from fastapi.testclient import TestClient

W, H = 320, 240


@pytest.fixture
def session(fixed_camera_shot):
    s = Session(fixed_camera_shot)
    yield s
    s.close()


@pytest.fixture
def client(session):
    with TestClient(create_app(session)) as c:
        yield c


def disk(folder) -> dict[str, str]:
    """Every file under ``folder`` and a hash of its bytes."""
    return {str(p.relative_to(folder)): hashlib.sha1(p.read_bytes()).hexdigest() for p in sorted(folder.rglob("*"))
            if p.is_file()}  # fmt: skip


def png_bytes(size=(W, H), ink=True) -> bytes:
    img = np.full((size[1], size[0], 3), 255, np.uint8)
    if ink:
        img[100:104, 40:280] = 20  # a horizontal stroke
        img[40:200, 158:162] = 20  # a vertical stroke
    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="PNG")
    return buf.getvalue()


def decode(png: bytes) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(png)))


def refused(r, status: int, words: str) -> None:
    assert r.status_code == status, r.text
    body = r.json()
    assert words.lower() in body["error"].lower(), body


# ----------------------------------------------------------------------------------------------- state, frames


def test_index_static_and_state(client):
    r = client.get("/")
    assert r.status_code == 200 and "drawover" in r.text and "/static/app.js" in r.text
    for name in ("app.js", "api.js", "timeline.js", "style.css"):
        assert client.get(f"/static/{name}").status_code == 200, name
    s = client.get("/api/state").json()
    assert s["name"] == "shot.json" and s["image"] == {"width": W, "height": H}
    assert [e["frame"] for e in s["shot"]["examples"]] == [30, 70]
    assert s["shot"]["examples"][0]["pairs_count"] > 100 and "pairs" not in s["shot"]["examples"][0]
    assert s["dirty"] is False and s["can_undo"] is False and s["clip"]["n_frames"] == 97
    assert any(j["name"] == "thigh_L" and j["parent"] == "hips" for j in s["joints"])


def test_frames_in_every_mode_and_bad_requests(client):
    imgs = {}
    for mode in ("original", "edited", "stylized"):
        r = client.get(f"/api/frame.png?frame=30&mode={mode}")
        assert r.status_code == 200 and r.headers["content-type"] == "image/png"
        imgs[mode] = decode(r.content)
        assert imgs[mode].shape == (H, W, 4)
    # the pose edit at frame 30 changes the picture, and stylizing changes it again
    assert np.abs(imgs["original"].astype(int) - imgs["edited"]).max() > 100
    assert np.abs(imgs["edited"].astype(int) - imgs["stylized"]).max() > 100
    lines = decode(client.get("/api/frame.png?frame=30&style=lines").content)
    assert lines[..., 3].min() == 255 and (lines[..., :3] < 80).any()  # black on opaque white
    half = decode(client.get("/api/frame.png?frame=30&scale=0.5").content)
    assert half.shape == (H // 2, W // 2, 4)
    r = client.get("/api/frame.png?frame=30&download=1")
    assert (
        "attachment" in r.headers["content-disposition"] and "shot_frame_0030.png" in r.headers["content-disposition"]
    )
    assert decode(r.content)[..., 3].min() == 255  # for drawing over: opaque
    refused(client.get("/api/frame.png?frame=300"), 422, "outside the clip")
    refused(client.get("/api/frame.png?frame=3&mode=wrong"), 400, "mode")
    refused(client.get("/api/frame.png?frame=3&style=oil"), 400, "style")
    refused(client.get("/api/frame.png?frame=3&scale=5"), 400, "scale")
    refused(client.get("/api/frame.png?frame=x"), 400, "frame")


def test_skeleton(client):
    sk = client.get("/api/skeleton?frame=30").json()
    names = {j["name"]: j for j in sk["joints"]}
    assert sk["root"] == "root" and names["thigh_L"]["posed"] and not names["thigh_R"]["posed"]
    assert all(0 <= j["xy"][0] <= W and 0 <= j["xy"][1] <= H for j in sk["joints"])
    refused(client.get("/api/skeleton?frame=-1"), 422, "outside")


# ----------------------------------------------------------------------------------------------- examples


def test_add_change_remove_example_and_refusals(client, fixed_camera_shot):
    before = disk(fixed_camera_shot.parent)
    s = client.post("/api/examples", json={"frame": 50}).json()
    ex = next(e for e in s["shot"]["examples"] if e["frame"] == 50)
    assert (ex["before"], ex["after"], ex["has_drawing"]) == (6, 6, False) and s["dirty"]
    refused(client.post("/api/examples", json={"frame": 50}), 409, "already has a drawing")
    refused(client.post("/api/examples", json={"frame": 500}), 422, "outside the shot")
    refused(client.post("/api/examples", content=b"{nope"), 400, "not valid json")
    s = client.patch("/api/examples/50", json={"before": 3, "after": 9}).json()
    ex = next(e for e in s["shot"]["examples"] if e["frame"] == 50)
    assert (ex["before"], ex["after"]) == (3, 9)
    refused(client.patch("/api/examples/50", json={"before": -2}), 422, "whole number")
    refused(client.patch("/api/examples/51", json={"before": 2}), 404, "no drawing at frame 51")
    s = client.delete("/api/examples/50").json()
    assert [e["frame"] for e in s["shot"]["examples"]] == [30, 70]
    refused(client.delete("/api/examples/50"), 404, "no drawing at frame 50")
    assert disk(fixed_camera_shot.parent) == before  # nothing is written before Save


def test_drawing_upload_and_every_bad_upload(client, fixed_camera_shot):
    folder = fixed_camera_shot.parent
    client.post("/api/examples", json={"frame": 50})
    before = disk(folder)
    refused(client.get("/api/examples/50/drawing"), 404, "no drawing yet")
    refused(client.post("/api/examples/50/drawing", files={"file": ("notes.txt", b"hello, not a picture")}), 415,
            "not a png")  # fmt: skip
    refused(client.post("/api/examples/50/drawing", files={"file": ("d.png", png_bytes((200, 100)))}), 422,
            "200x100")  # fmt: skip
    gif = io.BytesIO()
    Image.new("RGB", (W, H), "white").save(gif, format="GIF")
    refused(client.post("/api/examples/50/drawing", files={"file": ("d.gif", gif.getvalue())}), 415, "GIF")
    big = png_bytes() + b"\0" * (50 * 1024 * 1024)
    refused(client.post("/api/examples/50/drawing", files={"file": ("big.png", big)}), 413, "50 MB")
    for name in ("../../evil.png", "..", "sub/dir.png", "/etc/passwd.png", ".hidden.png"):
        refused(client.post("/api/examples/50/drawing", files={"file": ("d.png", png_bytes())}, data={"name": name}),
                400, "shot folder" if name != "/etc/passwd.png" else "")  # fmt: skip
    refused(client.post("/api/examples/51/drawing", files={"file": ("d.png", png_bytes())}), 404, "frame 51")
    refused(client.post("/api/examples/50/drawing", content=b"garbage", headers={"content-type": "text/plain"}), 400,
            "multipart")  # fmt: skip
    assert disk(folder) == before
    s = client.post("/api/examples/50/drawing", files={"file": ("mine.png", png_bytes())}).json()
    assert s["drawing"] == "drawings/f0050.png"
    ex = next(e for e in s["shot"]["examples"] if e["frame"] == 50)
    assert ex["has_drawing"] and ex["pending_drawing"]
    assert client.get("/api/examples/50/drawing").content == png_bytes()
    assert disk(folder) == before  # uploads wait for Save
    # a new drawing for frame 30 replaces frame 30's own drawing under its name (one file per example), but the
    # file on disk stays as it was until Save
    s = client.post("/api/examples/30/drawing", files={"file": ("x.png", png_bytes())}).json()
    assert s["drawing"] == "drawings/f0030.png" and disk(folder) == before
    assert client.get("/api/examples/30/drawing").content == png_bytes()
    # a name another example's drawing has is never taken: numbered instead
    s = client.post("/api/examples/50/drawing", files={"file": ("x.png", png_bytes())}, data={"name": "f0030.png"})
    assert s.json()["drawing"] == "drawings/f0030-2.png"


# ----------------------------------------------------------------------------------------------- pose


def test_pose_operations_change_the_frame(client, session):
    sk0 = {j["name"]: j["xy"] for j in client.get("/api/skeleton?frame=30").json()["joints"]}
    img0 = client.get("/api/frame.png?frame=30").content
    r = client.post("/api/examples/30/pose", json={"op": "rotate", "joint": "shoulder_L", "angles": {"view": 0.5}})
    assert r.status_code == 200, r.text
    assert "shoulder_L" in r.json()["pose"]["joints"]
    sk1 = {j["name"]: j["xy"] for j in client.get("/api/skeleton?frame=30").json()["joints"]}
    assert np.linalg.norm(np.subtract(sk1["hand_L"], sk0["hand_L"])) > 5
    assert np.allclose(sk1["shoulder_L"], sk0["shoulder_L"], atol=1e-6)  # turned about its own origin
    # the hand swings about the shoulder by the angle asked for, seen in the picture (about the view axis)
    a0 = np.subtract(sk0["hand_L"], sk0["shoulder_L"])
    a1 = np.subtract(sk1["hand_L"], sk1["shoulder_L"])
    turn = np.arctan2(a1[1], a1[0]) - np.arctan2(a0[1], a0[0])
    assert abs((turn + np.pi) % (2 * np.pi) - np.pi - 0.5) < 0.1
    assert client.get("/api/frame.png?frame=30").content != img0
    # IK: drag the foot 15 px to the right; the foot follows, the hips stay
    target = [sk1["foot_L"][0] + 15, sk1["foot_L"][1]]
    client.post("/api/examples/30/pose", json={"op": "ik", "joint": "foot_L", "target": target, "chain": 2})
    sk2 = {j["name"]: j["xy"] for j in client.get("/api/skeleton?frame=30").json()["joints"]}
    assert np.linalg.norm(np.subtract(sk2["foot_L"], target)) < 1.0
    assert np.allclose(sk2["hips"], sk1["hips"], atol=1e-6)
    # root: 10 px right in the picture
    client.post("/api/examples/30/pose", json={"op": "root", "delta": [10, 0]})
    sk3 = {j["name"]: j["xy"] for j in client.get("/api/skeleton?frame=30").json()["joints"]}
    assert np.allclose(np.subtract(sk3["root"], sk2["root"]), [10, 0], atol=0.05)
    # sliders: bone length and scale read back as set
    client.post("/api/examples/30/pose", json={"op": "length", "joint": "shin_L", "value": 1.5})
    client.post("/api/examples/30/pose", json={"op": "scale", "joint": "head", "value": 1.25})
    sk4 = {j["name"]: j for j in client.get("/api/skeleton?frame=30").json()["joints"]}
    assert sk4["shin_L"]["length"] == pytest.approx(1.5) and sk4["head"]["scale"] == pytest.approx(1.25)
    # reset one joint, then the whole pose
    client.post("/api/examples/30/pose", json={"op": "reset", "joint": "head"})
    assert "head" not in session.doc["examples"][0]["pose"]["joints"]
    client.post("/api/examples/30/pose", json={"op": "reset"})
    assert session.doc["examples"][0]["pose"] == {"joints": {}, "root_offset": [0, 0, 0]}
    # the result stays a valid shot
    session.save()
    open_shot(session.path)


def test_pose_gesture_is_one_undo_step_and_applies_totals(client, session):
    for k in range(1, 6):
        body = {"op": "rotate", "joint": "neck", "angles": {"view": 0.1 * k}, "gesture": "drag1"}
        client.post("/api/examples/30/pose", json=body)
    one = json.loads(json.dumps(session.doc["examples"][0]["pose"]["joints"]["neck"]))
    client.post("/api/undo")
    assert "neck" not in session.doc["examples"][0]["pose"]["joints"]
    client.post("/api/redo")
    assert session.doc["examples"][0]["pose"]["joints"]["neck"] == one
    client.post("/api/examples/30/pose", json={"op": "rotate", "joint": "neck", "angles": {"view": 0.5}})
    assert np.allclose(session.doc["examples"][0]["pose"]["joints"]["neck"]["rotvec"],
                       2 * np.asarray(one["rotvec"]), atol=1e-4)  # fmt: skip


def test_pose_refusals(client, fixed_camera_shot):
    before = disk(fixed_camera_shot.parent)
    v = client.get("/api/state").json()["version"]
    refused(client.post("/api/examples/30/pose", json={"op": "dance"}), 400, "unknown pose operation")
    refused(client.post("/api/examples/30/pose", json={"op": "rotate", "joint": "tail"}), 422, "joint 'tail'")
    refused(client.post("/api/examples/31/pose", json={"op": "reset"}), 404, "no drawing at frame 31")
    refused(client.post("/api/examples/30/pose", json={"op": "length", "joint": "shin_L", "value": 0}), 422, "factor")
    refused(client.post("/api/examples/30/pose", json={"op": "ik", "joint": "foot_L", "target": [1]}), 422, "target")
    refused(client.post("/api/examples/30/pose", json={"op": "ik", "joint": "foot_L", "target": [1, 2], "chain": 99}),
            422, "chain")  # fmt: skip
    refused(client.post("/api/examples/30/pose", json=[1, 2]), 400, "json object")
    assert client.get("/api/state").json()["version"] == v and disk(fixed_camera_shot.parent) == before


# ----------------------------------------------------------------------------------------------- pose fit


@pytest.fixture
def unposed_shot(fixed_camera_shot):
    """The demo shot cut to its first example (frame 30): the demo's own drawing, pose reset, no anchors/pairs."""
    data = json.loads(fixed_camera_shot.read_text())
    e = data["examples"][0]
    e["pose"] = {"joints": {}, "root_offset": [0, 0, 0]}
    e["anchors"] = []
    e.pop("pairs", None)
    data["examples"] = [e]
    fixed_camera_shot.write_text(json.dumps(data))
    return fixed_camera_shot


def _chamfer(session, frame):
    """Symmetric mean distance (px) between the visible lines at ``frame`` and the drawing's ink centre line."""
    from scipy.spatial import cKDTree

    from drawover.io.drawing import load_drawing

    lines = _line_points(session, frame)
    d = load_drawing(session.drawing_file(frame), (W, H))
    rows, cols = np.nonzero(d.skeleton)
    ink = np.stack([cols + 0.5, rows + 0.5], axis=1)
    return 0.5 * (cKDTree(ink).query(lines)[0].mean() + cKDTree(lines).query(ink)[0].mean())


def _joints_xy(c, frame=30):
    return {j["name"]: np.array(j["xy"]) for j in c.get(f"/api/skeleton?frame={frame}").json()["joints"]}


def test_fit_pose_to_the_drawing_is_one_undoable_edit(unposed_shot):
    s = Session(unposed_shot)
    with TestClient(create_app(s)) as c:
        old_pose = json.loads(json.dumps(s.doc["examples"][0]["pose"]))
        before = _chamfer(s, 30)
        img0 = c.get("/api/frame.png?frame=30").content
        r = c.post("/api/examples/30/pose", json={"op": "fit"})
        assert r.status_code == 200, r.text
        fit = r.json()["fit"]
        assert fit["residual_px_after"] < 0.7 * fit["residual_px_before"], fit
        assert "fitted" in fit["message"] and fit["joints"] >= 3
        pose = s.doc["examples"][0]["pose"]
        assert pose == r.json()["pose"] and "thigh_L" in pose["joints"]  # the leg the demo drawing lifts
        after = _chamfer(s, 30)
        assert after < 0.7 * before, (before, after)
        assert c.get("/api/frame.png?frame=30").content != img0
        st = c.get("/api/state").json()
        assert st["dirty"] and st["can_undo"] and st["fit"] is None
        # one undo step puts the old pose back, redo the fitted one
        assert c.post("/api/undo").status_code == 200
        assert s.doc["examples"][0]["pose"] == old_pose and not c.get("/api/state").json()["can_undo"]
        assert _chamfer(s, 30) == pytest.approx(before)
        c.post("/api/redo")
        assert s.doc["examples"][0]["pose"] == pose
        # the fitted pose is a valid shot
        s.save()
        shot, _, _ = open_shot(s.path)
        assert "thigh_L" in shot.examples[0].pose.joints
    s.close()


def test_fit_pose_limited_to_a_chain_starts_from_the_present_pose(unposed_shot):
    s = Session(unposed_shot)
    with TestClient(create_app(s)) as c:
        assert c.post("/api/examples/30/pose", json={"op": "fit"}).status_code == 200
        fitted = json.loads(json.dumps(s.doc["examples"][0]["pose"]))
        foot = np.array(_joints_xy(c)["foot_L"])
        on_drawing = _chamfer(s, 30)
        # knock the left leg out by hand, lengthen a bone of the other leg a little
        c.post("/api/examples/30/pose", json={"op": "rotate", "joint": "thigh_L", "angles": {"view": -1.0}})
        c.post("/api/examples/30/pose", json={"op": "length", "joint": "shin_R", "value": 1.02})
        assert np.linalg.norm(_joints_xy(c)["foot_L"] - foot) > 8
        knocked = _chamfer(s, 30)
        assert knocked > on_drawing + 0.1, (on_drawing, knocked)
        hand = json.loads(json.dumps(s.doc["examples"][0]["pose"]))
        r = c.post("/api/examples/30/pose", json={"op": "fit", "joint": "foot_L", "chain": 2})
        assert r.status_code == 200, r.text
        assert 1 <= r.json()["fit"]["joints"] <= 3  # the least change: a joint of the chain may stay unturned
        pose = s.doc["examples"][0]["pose"]
        chain = {"foot_L", "shin_L", "thigh_L"}
        for name, off in hand["joints"].items():  # every joint outside the chain is left as it was
            if name not in chain:
                assert pose["joints"][name] == off, name
        assert pose["root_offset"] == fitted["root_offset"]  # no root move for a chain
        # the leg is back on the drawing (a kick toward the camera is ambiguous in depth, so the foot may come
        # back to a slightly different place than the whole-body fit put it: the lines are what must match)
        back = _chamfer(s, 30)
        assert back < knocked - 0.1 and back <= on_drawing + 0.1, (on_drawing, knocked, back)
        c.post("/api/undo")
        assert s.doc["examples"][0]["pose"] == hand
    s.close()


def test_automatic_correspondence_bends_the_preview_onto_the_drawing(unposed_shot):
    """``anchors: "auto"`` in the editor: the preview matches the lines to the strokes with no anchors."""
    from scipy.spatial import cKDTree

    from drawover.io.drawing import load_drawing
    from drawover.stylize.chamfer import segment_points, visible_line_segments

    s = Session(unposed_shot)
    with TestClient(create_app(s)) as c:
        assert c.post("/api/examples/30/pose", json={"op": "fit"}).status_code == 200
        none = c.get("/api/examples/30/preview.png").content
        d = load_drawing(s.drawing_file(30), (W, H))
        rows, cols = np.nonzero(d.skeleton)
        ink = np.stack([cols + 0.5, rows + 0.5], axis=1)

        def stylized_chamfer() -> float:  # the preview's frame: this example's change at its frame
            lines = segment_points(visible_line_segments(s.camera, s.preview_vertices(30), s.character.mesh.faces,
                                                         weld=s.weld))  # fmt: skip
            return 0.5 * (cKDTree(ink).query(lines)[0].mean() + cKDTree(lines).query(ink)[0].mean())

        posed = stylized_chamfer()  # no anchors: the preview is the fitted pose
        r = c.patch("/api/examples/30", json={"auto_anchors": True})
        assert r.status_code == 200, r.text
        assert s.doc["examples"][0]["anchors"] == "auto"
        assert r.json()["shot"]["examples"][0]["anchors"] == "auto"
        found = s.correspondences(30)
        assert found.n_pairs >= 100 and np.all(found.anchor < 0)
        auto = stylized_chamfer()
        assert auto < 0.9 * posed, (posed, auto)  # measured 1.94 -> 1.67 px
        assert c.get("/api/examples/30/preview.png").content != none
        # saved as the shot format says, and read back
        c.post("/api/save")
        assert load_shot(unposed_shot).examples[0].anchors == "auto"
        # an anchor takes over (anchors guide the match), and then "auto" is refused until they are gone
        pts = _line_points(s, 30)
        p = pts[len(pts) // 3]
        add = c.post("/api/examples/30/anchors", json={"mesh_xy": p.tolist(), "xy": p.tolist()})
        assert add.status_code == 200, add.text
        assert isinstance(s.doc["examples"][0]["anchors"], list) and len(s.doc["examples"][0]["anchors"]) == 1
        refused(c.patch("/api/examples/30", json={"auto_anchors": True}), 409, "anchor")
        refused(c.patch("/api/examples/30", json={"auto_anchors": "yes"}), 422, "true or false")
        c.delete("/api/examples/30/anchors/0")
        assert c.patch("/api/examples/30", json={"auto_anchors": False}).status_code == 200
        assert s.doc["examples"][0]["anchors"] == []
    s.close()


def test_fit_pose_that_cannot_fit_changes_nothing(unposed_shot):
    s = Session(unposed_shot)
    with TestClient(create_app(s)) as c:
        folder = unposed_shot.parent
        refused(c.post("/api/examples/30/pose", json={"op": "fit", "joints": ["tail"]}), 422, "joint 'tail'")
        refused(c.post("/api/examples/30/pose", json={"op": "fit", "joints": 3}), 422, "joints")
        refused(c.post("/api/examples/30/pose", json={"op": "fit", "root": "yes"}), 422, "root")
        refused(c.post("/api/examples/31/pose", json={"op": "fit"}), 404, "no drawing at frame 31")
        c.post("/api/examples", json={"frame": 50})
        refused(c.post("/api/examples/50/pose", json={"op": "fit"}), 409, "no drawing yet")
        # a blank drawing: the fit's own "could not fit" message, and nothing changes
        c.post("/api/examples/30/drawing", files={"file": ("blank.png", png_bytes(ink=False))})
        before = disk(folder)
        doc = json.dumps(s.doc, sort_keys=True)
        v = s.version
        refused(c.post("/api/examples/30/pose", json={"op": "fit"}), 422, "could not fit")
        assert json.dumps(s.doc, sort_keys=True) == doc and s.version == v and disk(folder) == before
        assert c.get("/api/state").json()["fit"] is None
    s.close()


def test_partly_fitted_pose_is_applied_and_names_what_is_not_explained(unposed_shot, partial_fit):
    fit, calls = partial_fit
    s = Session(unposed_shot)
    with TestClient(create_app(s)) as c:
        c.post("/api/examples/30/pose", json={"op": "rotate", "joint": "thigh_L", "angles": {"view": 0.3}})
        c.post("/api/examples/30/pose", json={"op": "length", "joint": "thigh_L", "value": 1.1})
        hand = json.loads(json.dumps(s.doc["examples"][0]["pose"]))
        r = c.post("/api/examples/30/pose", json={"op": "fit"})
        assert r.status_code == 200, r.text
        got = r.json()["fit"]
        assert got["partial"] is True and got["message"].startswith("partly fitted")
        assert got["flags"] == [f.as_dict() for f in fit.flags]
        assert got["flags"][0]["kind"] == "unexplained" and got["flags"][0]["region_px"] == [196.0, 92.0, 238.0, 131.0]
        assert got["alternatives"] == [
            {"index": 0, "flipped": "thigh_L", "residual_px": 1.31, "prior_cost": 0.8},
            {"index": 1, "flipped": "(the local fit)", "residual_px": 1.25, "prior_cost": 0.9},
        ]
        assert got["prior_cost"] == 0.5 and got["joints"] == 2
        # the fit started from the hand-turned thigh; its result replaced that rotation, the bone length stayed
        assert {n: list(v) for n, v in calls[0]["start"].items()} == {"thigh_L": hand["joints"]["thigh_L"]["rotvec"]}
        pose = s.doc["examples"][0]["pose"]
        assert pose == r.json()["pose"]
        assert pose["joints"]["thigh_L"] == {"rotvec": [0.4, 0.0, 0.0],
                                             "translation": hand["joints"]["thigh_L"]["translation"]}  # fmt: skip
        assert pose["joints"]["shin_L"] == {"rotvec": [0.0, 0.0, 0.3]}
        assert pose["root_offset"] == pytest.approx([0.02, 0.0, 0.0])
        # applied as one edit, so the animator sees it, and one undo takes it back
        c.post("/api/undo")
        assert s.doc["examples"][0]["pose"] == hand
    s.close()


def test_a_depth_alternative_of_the_fit_is_one_undoable_edit(unposed_shot, partial_fit):
    fit, _ = partial_fit
    s = Session(unposed_shot)
    with TestClient(create_app(s)) as c:
        refused(c.post("/api/examples/30/pose", json={"op": "alternative", "index": 0}), 409, "press fit pose")
        c.post("/api/examples/30/pose", json={"op": "length", "joint": "shin_R", "value": 1.05})
        assert c.post("/api/examples/30/pose", json={"op": "fit"}).status_code == 200
        fitted = json.loads(json.dumps(s.doc["examples"][0]["pose"]))
        img_fitted = c.get("/api/frame.png?frame=30").content
        r = c.post("/api/examples/30/pose", json={"op": "alternative", "index": 0})
        assert r.status_code == 200, r.text
        assert r.json()["alternative"] == {"index": 0, "flipped": "thigh_L", "residual_px": 1.31, "prior_cost": 0.8}
        pose = s.doc["examples"][0]["pose"]
        assert pose == r.json()["pose"]
        alt = fit.alternatives[0]
        for name in ("thigh_L", "shin_L"):  # the alternative's rotation vectors replace the fitted ones
            assert pose["joints"][name]["rotvec"] == pytest.approx(alt.joints[name].tolist())
        assert pose["joints"]["shin_R"] == fitted["joints"]["shin_R"]  # what the fit did not turn stays
        assert pose["root_offset"] == pytest.approx([0.0, 0.01, 0.0])  # added to the pose the fit started from
        assert c.get("/api/frame.png?frame=30").content != img_fitted
        # undo goes back to the fit; there its alternatives still apply (the other one, then the first again)
        assert c.post("/api/undo").status_code == 200
        assert s.doc["examples"][0]["pose"] == fitted
        assert c.post("/api/examples/30/pose", json={"op": "alternative", "index": 1}).status_code == 200
        assert s.doc["examples"][0]["pose"]["joints"]["thigh_L"]["rotvec"] == pytest.approx([0.35, 0.0, 0.0])
        assert "shin_L" not in s.doc["examples"][0]["pose"]["joints"]  # the alternative leaves it unturned
        assert c.post("/api/examples/30/pose", json={"op": "alternative", "index": 0}).status_code == 200
        # bad indices change nothing
        v = s.version
        for bad in (2, -1, "0", True, None):
            refused(c.post("/api/examples/30/pose", json={"op": "alternative", "index": bad}), 422,
                    "found 2 depth alternative(s); give 0 to 1")  # fmt: skip
        assert s.version == v
        refused(c.post("/api/examples/31/pose", json={"op": "alternative", "index": 0}), 404, "no drawing at frame 31")
        # an edit of the example makes them stale
        c.post("/api/examples/30/pose", json={"op": "rotate", "joint": "foot_L", "angles": {"view": 0.2}})
        edited = json.loads(json.dumps(s.doc["examples"][0]["pose"]))
        refused(c.post("/api/examples/30/pose", json={"op": "alternative", "index": 0}), 409, "no longer apply")
        refused(c.post("/api/examples/30/pose", json={"op": "alternative", "index": 0}), 409, "press fit pose")
        assert s.doc["examples"][0]["pose"] == edited
    s.close()


# ----------------------------------------------------------------------------------------------- anchors


def _line_points(session, frame):
    """The visible line points anchors snap to (the chains the correspondence stage uses)."""
    return np.asarray(session._example_frame(frame).chains.xy)


def test_snap_both_sides(client, session):
    pts = _line_points(session, 30)
    p = pts[len(pts) // 2]
    r = client.post("/api/examples/30/snap", json={"xy": [p[0] + 3, p[1] + 2], "side": "mesh"}).json()
    assert r["distance"] <= np.hypot(3, 2) + 1e-6
    assert np.min(np.linalg.norm(pts - r["at"], axis=1)) < 0.5  # lands on a visible line point
    ink = session._ink(30)
    rows, cols = np.nonzero(ink.ink)
    q = np.array([cols[0] + 0.5 + 4, rows[0] + 0.5])
    s = client.post("/api/examples/30/snap", json={"xy": q.tolist(), "side": "ink"}).json()
    assert s["on_ink"] and ink.on_ink(s["xy"])
    refused(client.post("/api/examples/30/snap", json={"xy": [W + 5, 10], "side": "mesh"}), 422, "outside")
    refused(client.post("/api/examples/30/snap", json={"xy": [5, 10], "side": "moon"}), 400, "side")
    refused(client.post("/api/examples/30/snap", json={"xy": [1, 1], "side": "mesh"}), 422, "no visible line")


def test_anchor_add_move_delete_and_refusals(client, session, fixed_camera_shot):
    folder = fixed_camera_shot.parent
    pts = _line_points(session, 30)
    n0 = len(session.doc["examples"][0]["anchors"])
    before_disk = disk(folder)
    p = pts[len(pts) // 3]
    r = client.post("/api/examples/30/anchors", json={"mesh_xy": p.tolist(), "xy": [p[0] + 6, p[1]]})
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["index"] == n0 and len(body["anchors"]) == n0 + 1
    a = body["anchors"][-1]
    assert np.min(np.linalg.norm(pts - a["mesh_at"], axis=1)) < 0.5
    assert session._ink(30).on_ink(a["xy"])
    refused(client.post("/api/examples/30/anchors", json={"mesh_xy": p.tolist(), "xy": [p[0] + 6, p[1]]}), 409,
            "already has an anchor")  # fmt: skip
    v = session.version
    refused(client.post("/api/examples/30/anchors", json={"mesh_xy": p.tolist(), "xy": [W + 1, 5]}), 422,
            "outside the 320x240 image")  # fmt: skip
    refused(client.post("/api/examples/30/anchors", json={"mesh_xy": [-3, 5], "xy": [5, 5]}), 422, "outside")
    refused(client.post("/api/examples/30/anchors", json={"mesh_xy": [3, 5]}), 422, "drawing must be")
    refused(client.post("/api/examples/31/anchors", json={"mesh_xy": [3, 5], "xy": [5, 5]}), 404, "frame 31")
    refused(client.patch(f"/api/examples/30/anchors/{n0 + 5}", json={"xy": [5, 5]}), 404, "no anchor")
    refused(client.patch(f"/api/examples/30/anchors/{n0}", json={"xy": [5, H + 9]}), 422, "outside")
    refused(client.patch(f"/api/examples/30/anchors/{n0}", json={}), 400, "mesh_xy")
    assert session.version == v
    # drag the drawing end, in a gesture
    for k in range(3):
        r = client.patch(f"/api/examples/30/anchors/{n0}", json={"xy": [p[0] + 6 + k, p[1] + 1], "gesture": "a"})
        assert r.status_code == 200, r.text
    assert session._ink(30).on_ink(r.json()["anchors"][n0]["xy"])
    q = pts[2 * len(pts) // 3]
    r = client.patch(f"/api/examples/30/anchors/{n0}", json={"mesh_xy": q.tolist()})
    assert np.linalg.norm(np.subtract(r.json()["anchors"][n0]["mesh_at"], q)) < 1.0
    r = client.delete(f"/api/examples/30/anchors/{n0}")
    assert len(r.json()["anchors"]) == n0
    refused(client.delete(f"/api/examples/30/anchors/{n0}"), 404, "no anchor")
    assert disk(folder) == before_disk


def test_preview_follows_the_anchors(client, session):
    img = decode(client.get("/api/examples/30/preview.png").content)
    edited = decode(client.get("/api/frame.png?frame=30").content)
    assert img.shape == (H, W, 4) and np.abs(img.astype(int) - edited).max() > 100  # the drawing bends it
    # move one anchor's drawing end: the preview changes
    a = session.doc["examples"][0]["anchors"][0]
    client.patch("/api/examples/30/anchors/0", json={"xy": [a["xy"][0] - 25, a["xy"][1] + 20]})
    img2 = decode(client.get("/api/examples/30/preview.png").content)
    assert np.abs(img2.astype(int) - img).max() > 100
    # quick: right after a change, the curves that did not change are kept and the rest retraced later
    a1 = session.doc["examples"][0]["anchors"][1]
    client.patch("/api/examples/30/anchors/1", json={"xy": [a1["xy"][0] + 15, a1["xy"][1]]})
    quick = decode(client.get("/api/examples/30/preview.png?quick=1").content)
    full = decode(client.get("/api/examples/30/preview.png").content)
    assert quick.shape == full.shape == (H, W, 4)
    assert np.abs(quick.astype(int) - img2).max() > 50  # it already shows the move
    again = decode(client.get("/api/examples/30/preview.png?quick=1").content)
    assert np.array_equal(again, full)  # once the full result exists, quick gives it
    refused(client.get("/api/examples/31/preview.png"), 404, "frame 31")
    refused(client.get("/api/examples/30/preview.png?scale=3"), 400, "scale")


# ----------------------------------------------------------------------------------------------- history, save, export


def test_undo_redo_every_kind_of_edit(client, session):
    refused(client.post("/api/redo"), 409, "nothing to redo")
    refused(client.post("/api/undo"), 409, "nothing to undo")
    start = json.dumps(session.doc, sort_keys=True)
    client.post("/api/examples", json={"frame": 50})
    client.patch("/api/examples/50", json={"after": 2})
    client.post("/api/examples/50/drawing", files={"file": ("d.png", png_bytes())})
    client.post("/api/examples/30/pose", json={"op": "root", "delta": [3, 0]})
    client.delete("/api/examples/30/anchors/0")
    states = []
    while client.get("/api/state").json()["can_undo"]:
        states.append(json.dumps(session.doc, sort_keys=True))
        assert client.post("/api/undo").status_code == 200
    assert len(states) == 5 and json.dumps(session.doc, sort_keys=True) == start
    assert client.get("/api/state").json()["dirty"] is False
    for s in reversed(states):
        assert client.post("/api/redo").json()["can_undo"]
        assert json.dumps(session.doc, sort_keys=True) == s


def test_save_writes_drawings_and_the_shot_and_reopens(client, session, fixed_camera_shot):
    folder = fixed_camera_shot.parent
    client.post("/api/examples", json={"frame": 50})
    client.post("/api/examples/50/drawing", files={"file": ("d.png", png_bytes())})
    r = client.post("/api/save").json()
    assert r["dirty"] is False and r["missing_drawings"] == []
    assert (folder / "drawings" / "f0050.png").read_bytes() == png_bytes()
    assert not list(folder.glob(".*.part"))
    shot, _, _ = open_shot(fixed_camera_shot)  # drawings and all
    assert [e.frame for e in shot.examples] == [30, 70, 50] or [e.frame for e in shot.examples] == [30, 50, 70]
    assert len(shot.examples[0].pairs) > 100  # pairs made by another program are kept
    again = Session(fixed_camera_shot)
    assert again.doc == session.doc and not again.dirty
    again.close()
    # saving a shot with a frame that still lacks its drawing works, and says so
    client.post("/api/examples", json={"frame": 10})
    assert client.post("/api/save").json()["missing_drawings"] == [10]
    assert load_shot(fixed_camera_shot).examples[0].frame == 10


def test_export_runs_in_the_background_and_offers_downloads(client, session, fixed_camera_shot, tmp_path):
    refused(client.get("/api/export/files/stylized.glb"), 404, "not been exported")
    client.post("/api/examples", json={"frame": 50})
    refused(client.post("/api/export"), 409, "no drawing yet")
    client.delete("/api/examples/50")
    r = client.post("/api/export")
    assert r.status_code == 200 and r.json()["state"] == "running"
    refused(client.post("/api/export"), 409, "already running")
    session.export.wait(300)
    st = client.get("/api/export").json()
    assert st["state"] == "done", st
    assert st["progress"] == 1.0 and set(st["files"]) == {"stylized.glb", "preview.mp4", "report.json"}
    glb = client.get("/api/export/files/stylized.glb")
    assert glb.status_code == 200 and glb.content[:4] == b"glTF"
    (tmp_path / "dl.glb").write_bytes(glb.content)
    c = load_gltf(tmp_path / "dl.glb")
    assert c.mesh.n_morph == 2 and "stylized" in c.clip_names
    assert client.get("/api/export/files/preview.mp4").content[4:8] == b"ftyp"
    for bad in ("../shot.json", "..%2Fshot.json", "frames/0000.png", "/etc/passwd"):
        r = client.get(f"/api/export/files/{bad}")
        assert r.status_code in (400, 404) and "error" in r.json(), bad


def test_new_shot_from_a_character(demo_source, tmp_path):
    import shutil

    glb = tmp_path / "creature.glb"
    shutil.copy(demo_source / "creature.glb", glb)
    s = Session(tmp_path / "creature_shot.json", character_path=glb)
    assert s.is_new and s.dirty and s.doc["examples"] == [] and s.doc["character"]["path"] == "creature.glb"
    with TestClient(create_app(s)) as c:
        assert c.get("/api/frame.png?frame=0").status_code == 200
        c.post("/api/examples", json={"frame": 12})
        c.post("/api/save")
    assert load_shot(tmp_path / "creature_shot.json").examples[0].frame == 12
    s.close()


def test_a_pose_left_to_automatic_fitting_still_shows(fixed_camera_shot):
    data = json.loads(fixed_camera_shot.read_text())
    data["examples"][0]["pose"] = "auto"
    fixed_camera_shot.write_text(json.dumps(data))
    s = Session(fixed_camera_shot)
    with TestClient(create_app(s)) as c:
        assert c.get("/api/frame.png?frame=30").status_code == 200
        assert c.get("/api/skeleton?frame=30").status_code == 200
        refused(c.post("/api/examples/30/pose", json={"op": "root", "delta": [1, 0]}), 409, "'auto'")
        assert c.post("/api/examples/30/pose", json={"op": "reset"}).status_code == 200
        assert s.doc["examples"][0]["pose"] == {"joints": {}, "root_offset": [0, 0, 0]}
    s.close()


def test_opening_a_bad_shot_says_what_is_wrong(fixed_camera_shot, tmp_path, capsys):
    from drawover.cli import main
    from drawover.errors import BadShotError

    data = json.loads(fixed_camera_shot.read_text())
    data["character"]["path"] = "missing.glb"
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(data))
    with pytest.raises(BadShotError, match="character.path"):
        Session(bad)
    assert main(["edit", str(bad), "--port", "0"]) == 2
    assert "character.path" in capsys.readouterr().err
    assert main(["edit", str(tmp_path / "nothing.json"), "--port", "0"]) == 2
