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


class Editor(httpx.Client):
    """A client of a running ``drawover edit``, sending the token of the address it printed.

    ``url`` is that address (``http://127.0.0.1:PORT/?token=...``), ``base`` the part before the path, ``token``
    the token; requests take paths (``ed.get("/api/state")``).
    """

    def __init__(self, url: str) -> None:
        from urllib.parse import parse_qs, urlsplit

        parts = urlsplit(url)
        self.url, self.base = url, f"{parts.scheme}://{parts.netloc}"
        self.token = parse_qs(parts.query)["token"][0]
        super().__init__(base_url=self.base, headers={"X-Drawover-Token": self.token}, timeout=10)


def _start(shot: Path, env_extra: dict[str, str] | None = None) -> tuple[subprocess.Popen, Editor]:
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
            url = line.split()[2]
    if url is None:
        proc.kill()
        raise AssertionError("the editor did not print its URL:\n" + "".join(lines))
    ed = Editor(url)
    while time.time() < deadline:
        try:
            if ed.get("/api/state", timeout=2).status_code == 200:
                return proc, ed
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
    proc, ed = _start(fixed_camera_shot)
    try:
        assert ed.base.startswith("http://127.0.0.1:") and len(ed.token) >= 40  # 32 random bytes, URL-safe
        state = ed.get("/api/state").json()
        assert state["name"] == "shot.json"
        assert "drawover" in httpx.get(f"{ed.base}/").text  # the page loads without the token (and then says so)
        # a page on another site that made its name resolve here (DNS rebinding), or posting from elsewhere: refused
        assert ed.get("/api/state", headers={"host": "evil.example"}).status_code == 403
        r = ed.patch("/api/examples/30", json={"before": 2}, headers={"origin": "http://evil.example"})
        assert r.status_code == 403 and ed.get("/api/state").json()["version"] == state["version"]
        # without the token, or with another: refused, saying which address to open
        for r in (httpx.get(f"{ed.base}/api/state"), httpx.get(f"{ed.base}/api/state", params={"token": "x" * 43}),
                  httpx.patch(f"{ed.base}/api/examples/30", json={"before": 2})):  # fmt: skip
            assert r.status_code == 403 and "open the address the editor printed" in r.json()["error"]
        assert ed.get("/api/state").json()["version"] == state["version"]
        # the page opened at the printed address gets the token as a cookie its requests (and <img>s) carry
        page = httpx.get(ed.url)
        cookie = page.headers["set-cookie"]
        assert f"drawover-token-{ed.base.rsplit(':', 1)[1]}={ed.token}" in cookie
        assert "httponly" in cookie.lower() and "samesite=strict" in cookie.lower()
        assert httpx.get(f"{ed.base}/api/state", cookies=page.cookies).status_code == 200
    finally:
        proc.terminate()
        proc.wait(20)


@pytest.mark.skipif(not Path("/proc/self/fd").is_dir(), reason="needs /proc to watch the save's temporary file")
def test_killing_the_server_mid_save_keeps_the_previous_shot(fixed_camera_shot, tmp_path):
    shot = fixed_camera_shot
    old = shot.read_bytes()
    flag = tmp_path / "saving"
    proc, ed = _start(shot, {"SLOW_SAVE": str(flag)})
    try:
        r = ed.patch("/api/examples/30", json={"before": 3, "after": 4})
        assert r.status_code == 200

        def save() -> None:
            try:
                ed.post("/api/save", timeout=120)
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
