"""``drawover view``'s input: where the drawing camera comes from, bad files (one line, exit 2), who may ask."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from drawover.cli import main
from drawover.view.camera import look_at_camera
from drawover.viewer.scene import open_result
from tests.viewer.conftest import CAM, DRAWING_FRAME

ROOT = Path(__file__).resolve().parents[2]


def _shot_camera():
    return look_at_camera(CAM["eye"], CAM["target"], CAM["up"], CAM["yfov_deg"], CAM["width"], CAM["height"])


def test_the_camera_is_the_shot_that_report_json_names(result_copy):
    res = open_result(result_copy)  # the report says shot.json: found in the folder above the output folder
    assert str(result_copy.parent.parent / "shot.json") in res.notes[0]
    want = _shot_camera()
    assert res.camera is not None
    np.testing.assert_allclose(res.camera.T_world_camera, want.T_world_camera, atol=1e-12)
    assert (res.camera.fx, res.camera.width, res.camera.height) == (want.fx, 320, 240)
    assert res.first_frame == 10 and res.fps == 24.0  # the stylized clip's key 0 is the shot's frame 10
    (d,) = res.drawings
    assert (d.frame, d.name, d.path) == (DRAWING_FRAME, "drawover_f0020", result_copy.parent.parent / "d20.png")
    scene = res.as_json()
    assert scene["camera"]["T_world_camera"] == want.T_world_camera.tolist() and "d20" not in json.dumps(scene)


def test_a_moved_shot_leaves_no_camera_and_says_so_unless_given(result_copy, tmp_path):
    shot = result_copy.parent.parent / "shot.json"
    moved = tmp_path / "elsewhere.json"
    data = json.loads(shot.read_text())
    data["examples"][0]["drawing"] = str(result_copy.parent.parent / "d20.png")
    moved.write_text(json.dumps(data))
    shot.unlink()
    res = open_result(result_copy)
    assert res.camera is None and "not there now" in res.notes[0] and "--shot" in res.notes[0]
    assert res.drawings[0].name == "drawover_f0020" and res.drawings[0].path is None  # the report still names it
    res = open_result(result_copy, moved)
    assert res.camera is not None and str(moved) in res.notes[0]
    np.testing.assert_allclose(res.camera.T_world_camera, _shot_camera().T_world_camera, atol=1e-12)


def test_a_report_about_another_file_is_not_used(result_copy):
    other = result_copy.with_name("copy.glb")
    other.write_bytes(result_copy.read_bytes())
    res = open_result(other)
    assert res.camera is None and res.drawings == () and "no report.json of copy.glb" in res.notes[0]


@pytest.mark.parametrize("case", ["missing", "folder", "suffix", "not_glb", "truncated", "no_mesh", "bad_shot"])
def test_bad_input_is_one_line_exit_2(case, result_copy, tmp_path, capsys):
    glb, extra = result_copy, []
    if case == "missing":
        glb = tmp_path / "nope.glb"
    elif case == "folder":
        glb = tmp_path / "dir.glb"
        glb.mkdir()
    elif case == "suffix":
        glb = result_copy.with_suffix(".gltf")
        glb.write_bytes(result_copy.read_bytes())
    elif case == "not_glb":
        glb = tmp_path / "x.glb"
        glb.write_text("hello")
    elif case == "truncated":
        glb = tmp_path / "t.glb"
        glb.write_bytes(result_copy.read_bytes()[:5000])
    elif case == "no_mesh":
        glb = tmp_path / "empty.glb"
        body = json.dumps({"asset": {"version": "2.0"}}).encode() + b"  "
        body += b" " * (-len(body) % 4)
        glb.write_bytes(b"glTF" + (2).to_bytes(4, "little") + (20 + len(body)).to_bytes(4, "little")
                        + len(body).to_bytes(4, "little") + b"JSON" + body)  # fmt: skip
    elif case == "bad_shot":
        extra = ["--shot", str(tmp_path / "no_shot.json")]
    assert main(["view", str(glb), "--no-browser", *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("drawover: error: ")
    assert ("no_shot.json" if case == "bad_shot" else glb.name) in err, err


def test_a_taken_port_is_one_line_exit_2(result_copy, capsys):
    import socket

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen(1)
        port = taken.getsockname()[1]
        assert main(["view", str(result_copy), "--no-browser", "--port", str(port)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and f"cannot listen on 127.0.0.1:{port}" in err and "--port 0" in err
    assert main(["view", str(result_copy), "--no-browser", "--port", "70000"]) == 2
    assert "--port 70000" in capsys.readouterr().err


def test_the_command_serves_only_with_its_token(result_copy):
    """``drawover view`` as a user runs it: the printed address lets the page in; without its token, or from
    another page, the file and the scene are refused."""
    env = {**os.environ, "PYTHONPATH": f"{ROOT / 'src'}{os.pathsep}{ROOT}"}
    proc = subprocess.Popen([sys.executable, "-m", "drawover", "view", str(result_copy), "--no-browser"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)  # fmt: skip
    try:
        lines = [proc.stdout.readline() for _ in range(2)]
        assert "drawing camera: perspective camera of" in lines[0], lines
        url = lines[1].split()[2]
        assert url.startswith("http://127.0.0.1:") and "?token=" in url
        base, token = url.split("/?token=")

        def get(path, headers=None):
            req = urllib.request.Request(base + path, headers=headers or {})
            try:
                with urllib.request.urlopen(req, timeout=10) as r:
                    return r.status, r.read()
            except urllib.error.HTTPError as e:
                return e.code, e.read()

        deadline = time.time() + 20
        while get("/")[0] != 200 and time.time() < deadline:
            time.sleep(0.1)
        assert get("/static/three/three.module.js")[0] == 200  # the page's files: no token needed
        for path in ("/api/scene", "/api/model.glb", "/api/drawings/0"):
            assert get(path)[0] == 403
            assert get(path, {"X-Drawover-Token": token[:-1] + "x"})[0] == 403
            assert get(path, {"X-Drawover-Token": token, "Origin": "http://evil.example"})[0] == 403
            assert get(path, {"X-Drawover-Token": token, "Host": "evil.example"})[0] == 403
        status, body = get("/api/model.glb", {"X-Drawover-Token": token})
        assert status == 200 and body == result_copy.read_bytes()
        status, body = get(f"/api/scene?token={token}")
        assert status == 200 and json.loads(body)["camera"]["width"] == 320
        status, body = get("/api/drawings/0", {"X-Drawover-Token": token})
        assert status == 200 and body == (result_copy.parent.parent / "d20.png").read_bytes()
        assert get("/api/drawings/1", {"X-Drawover-Token": token})[0] == 404
    finally:
        proc.terminate()  # the process this test started
        proc.wait(10)
