"""``drawover edit`` as a real process: it prints its URL, serves on 127.0.0.1, and a kill mid-save loses nothing."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import pytest

from drawover.cli import build_parser
from drawover.shot import load_shot

# Runs `drawover edit` in a child process; with SLOW_SAVE set, the fsync of the shot file's temporary
# file announces itself in that file and then hangs, so the test can kill the server mid-save.
CHILD = r"""
import os, sys, time
flag = os.environ.get("SLOW_SAVE")
if flag:
    real_fsync = os.fsync
    def slow_fsync(fd):
        name = os.readlink(f"/proc/self/fd/{fd}")
        if "shot.json" in os.path.basename(name) and name.endswith(".part"):
            with open(flag, "w") as f:
                f.write(name)
            time.sleep(120)
        real_fsync(fd)
    os.fsync = slow_fsync
from drawover.cli import main
sys.exit(main(["edit", sys.argv[1], "--port", "0"]))
"""


def _start(shot: Path, env_extra: dict[str, str] | None = None) -> tuple[subprocess.Popen, str]:
    env = {**os.environ, **(env_extra or {}), "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, "-c", CHILD, str(shot)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, env=env)  # fmt: skip
    lines: list[str] = []
    deadline = time.time() + 60
    url = None
    while time.time() < deadline and url is None:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
        if line.startswith("drawover editor: http://"):  # the URL line (others may name another editor's)
            url = line.split("http://", 1)[1].split()[0].rstrip("/")
    if url is None:
        proc.kill()
        raise AssertionError("the editor did not print its URL:\n" + "".join(lines))
    base = f"http://{url}"
    while time.time() < deadline:
        try:
            if httpx.get(f"{base}/api/state", timeout=2).status_code == 200:
                return proc, base
        except httpx.HTTPError:
            time.sleep(0.2)
    proc.kill()
    raise AssertionError("the editor never answered")


def test_edit_parser_defaults_to_this_computer_only():
    args = build_parser().parse_args(["edit", "shot.json"])
    assert args.host == "127.0.0.1" and args.port == 8765
    args = build_parser().parse_args(["edit", "c.glb", "--host", "0.0.0.0", "--port", "0"])
    assert args.host == "0.0.0.0" and args.port == 0


def test_edit_prints_its_url_and_serves_on_localhost(fixed_camera_shot):
    proc, base = _start(fixed_camera_shot)
    try:
        assert base.startswith("http://127.0.0.1:")
        state = httpx.get(f"{base}/api/state").json()
        assert state["name"] == "shot.json"
        assert "drawover" in httpx.get(f"{base}/").text
        # a page on another site that made its name resolve here (DNS rebinding), or posting from elsewhere: refused
        assert httpx.get(f"{base}/api/state", headers={"host": "evil.example"}).status_code == 403
        r = httpx.patch(f"{base}/api/examples/30", json={"before": 2}, headers={"origin": "http://evil.example"})
        assert r.status_code == 403 and httpx.get(f"{base}/api/state").json()["version"] == state["version"]
    finally:
        proc.terminate()
        proc.wait(20)


@pytest.mark.skipif(not Path("/proc/self/fd").is_dir(), reason="needs /proc to watch the save's temporary file")
def test_killing_the_server_mid_save_keeps_the_previous_shot(fixed_camera_shot, tmp_path):
    shot = fixed_camera_shot
    old = shot.read_bytes()
    flag = tmp_path / "saving"
    proc, base = _start(shot, {"SLOW_SAVE": str(flag)})
    try:
        r = httpx.patch(f"{base}/api/examples/30", json={"before": 3, "after": 4})
        assert r.status_code == 200

        def save() -> None:
            try:
                httpx.post(f"{base}/api/save", timeout=120)
            except httpx.HTTPError:
                pass  # the server is killed before it answers

        saver = threading.Thread(target=save, daemon=True)
        saver.start()
        deadline = time.time() + 60
        while not flag.exists() and time.time() < deadline:
            time.sleep(0.05)
        assert flag.exists(), "the save never reached the shot file"
        part = Path(flag.read_text())
        assert part.exists() and part.parent == shot.parent and part.stat().st_size > 0  # the new text, not yet renamed
        assert shot.read_bytes() == old
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert shot.read_bytes() == old  # the previous shot file, whole
    s = load_shot(shot)
    assert (s.examples[0].before, s.examples[0].after) == (10, 12)
    assert json.loads(old)["examples"][0]["before"] == 10


def test_edit_says_so_when_the_port_is_taken(fixed_camera_shot):
    import socket

    from drawover.cli import main

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        port = s.getsockname()[1]
        assert main(["edit", str(fixed_camera_shot), "--port", str(port)]) == 2
