"""No lost work, at the API and process level: the lock, autosave and recovery, Ctrl+C, changes on disk, drops.

Each test checks what is on disk (the shot file, the recovery folder, the drawings) against what was done,
not what the editor says about it.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import signal
import socket
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from drawover.editor.lock import OTHER_HOST_STALE_S, LockHolder, ShotLock, lock_path
from drawover.editor.recovery import RecoveryStore, recovery_dir
from drawover.editor.safety import Safety
from drawover.editor.server import create_app
from drawover.editor.session import Session
from drawover.shot import load_shot

with warnings.catch_warnings():
    warnings.simplefilter("ignore")  # starlette's note about httpx2
    from fastapi.testclient import TestClient

W, H = 320, 240


def png_bytes(size=(W, H), rows=(100, 104)) -> bytes:
    img = np.full((size[1], size[0], 3), 255, np.uint8)
    img[rows[0]:rows[1], 40:280] = 20  # one horizontal stroke
    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="PNG")
    return buf.getvalue()


@pytest.fixture
def opened(fixed_camera_shot):
    """An editor on the demo shot: ``(session, client)``."""
    s = Session(fixed_camera_shot)
    with TestClient(create_app(s)) as c:
        yield s, c
    s.close()


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def _write_lock(shot: Path, **fields) -> None:
    holder = {"pid": os.getpid(), "host": socket.gethostname(), "port": 9999, "started": time.time(),
              "token": "someone-else", "process_start": None, **fields}  # fmt: skip
    lock_path(shot).write_text(LockHolder(**holder).to_json())


# ----------------------------------------------------------------------------------------------- the lock


def test_one_lock_per_shot_until_released(tmp_path):
    shot = tmp_path / "shot.json"
    a, b = ShotLock(shot), ShotLock(shot)
    assert a.acquire(8765) is None and a.held
    holder = b.acquire()
    assert holder is not None and not b.held
    assert holder.pid == os.getpid() and holder.port == 8765 and "http://127.0.0.1:8765/" in holder.describe()
    assert json.loads(lock_path(shot).read_text())["pid"] == os.getpid()
    a.release()
    assert not lock_path(shot).exists()
    assert b.acquire() is None and b.held
    b.release()


@pytest.mark.parametrize("case", ["dead process", "this process, no live lock", "pid reused", "old, other host",
                                  "unreadable"])  # fmt: skip
def test_a_stale_lock_is_taken_over(tmp_path, case):
    shot = tmp_path / "shot.json"
    if case == "dead process":
        _write_lock(shot, pid=_dead_pid())
    elif case == "this process, no live lock":
        _write_lock(shot)  # the token of no ShotLock here: left by an editor object that is gone
    elif case == "pid reused":
        _write_lock(shot, pid=os.getppid(), process_start="1")  # that pid runs, but started at another time
    elif case == "old, other host":
        _write_lock(shot, host="another-computer")
        old = time.time() - OTHER_HOST_STALE_S - 5
        os.utime(lock_path(shot), (old, old))
    else:
        lock_path(shot).write_text("{not json")
        os.utime(lock_path(shot), (time.time() - 60, time.time() - 60))
    lock = ShotLock(shot)
    assert lock.acquire() is None and lock.still_held()
    assert json.loads(lock_path(shot).read_text())["token"] == lock.mine.token
    assert not list(tmp_path.glob("*.stale"))
    lock.release()


def test_a_lock_file_being_written_holds_the_shot(tmp_path):
    """An empty (or unreadable) lock file just made: another editor is between creating and writing it."""
    shot = tmp_path / "shot.json"
    lock_path(shot).write_text("")
    lock = ShotLock(shot)
    holder = lock.acquire()
    assert holder is not None and not lock.held  # not this editor's: it must not edit
    assert "another editor (starting" in holder.describe()


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc for the process start time")
def test_a_live_lock_is_respected(tmp_path):
    from drawover.editor.lock import _process_start

    shot = tmp_path / "shot.json"
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        _write_lock(shot, pid=sleeper.pid, process_start=_process_start(sleeper.pid))
        assert ShotLock(shot).acquire() is not None
        _write_lock(shot, host="another-computer")  # refreshed just now on another computer
        assert ShotLock(shot).acquire() is not None
    finally:
        sleeper.kill()
        sleeper.wait()


def test_a_second_editor_is_read_only_and_takes_over_when_the_first_closes(fixed_camera_shot):
    first = Session(fixed_camera_shot)
    app1 = create_app(first)
    second = Session(fixed_camera_shot)
    with TestClient(app1) as c1, TestClient(create_app(second)) as c2:
        disk = c2.get("/api/disk").json()
        assert disk["read_only"] and "read-only" in disk["read_only"] and f"process {os.getpid()}" in disk["read_only"]
        before = fixed_camera_shot.read_bytes()
        edits = [("post", "/api/examples", {"frame": 50}), ("patch", "/api/examples/30", {"before": 2}),
                 ("delete", "/api/examples/30", None), ("post", "/api/save", None), ("post", "/api/undo", None),
                 ("post", "/api/examples/30/pose", {"op": "reset"}), ("delete", "/api/examples/30/anchors/0", None),
                 ("post", "/api/export", None), ("post", "/api/recovery", {"action": "recover"})]  # fmt: skip
        for method, path, body in edits:
            r = c2.request(method, path, json=body)
            assert r.status_code == 423, (path, r.text)
            assert "open in the editor" in r.json()["error"] or "open in another editor" in r.json()["error"]
        r = c2.post("/api/frames/12/drawing", files={"file": ("d.png", png_bytes())})
        assert r.status_code == 423
        assert second.doc == first.doc and fixed_camera_shot.read_bytes() == before
        assert c2.get("/api/frame.png?frame=30").status_code == 200  # looking is fine
        # the first editor saves: the read-only one follows the file
        c1.patch("/api/examples/30", json={"before": 4})
        c1.post("/api/save")
        disk = c2.get("/api/disk").json()
        assert disk["reloaded"] and second.doc["examples"][0]["before"] == 4
        first.close()  # the first editor stops: the second may edit now
        disk = c2.get("/api/disk").json()
        assert disk["took_over"] and disk["read_only"] is None
        assert c2.patch("/api/examples/30", json={"before": 5}).status_code == 200
        assert json.loads(lock_path(fixed_camera_shot).read_text())["token"] == Safety.of(second).lock.mine.token
    second.close()
    assert not lock_path(fixed_camera_shot).exists()


def test_a_shot_in_a_folder_that_cannot_be_written_opens_read_only(fixed_camera_shot, monkeypatch):
    import drawover.editor.lock as lock_module

    real_open = os.open

    def no_lock(path, *args, **kw):
        if str(path).endswith(".lock"):
            raise PermissionError(13, "Permission denied", str(path))
        return real_open(path, *args, **kw)

    s = Session(fixed_camera_shot)
    monkeypatch.setattr(lock_module.os, "open", no_lock)
    with TestClient(create_app(s)) as c:
        disk = c.get("/api/disk").json()
        assert "cannot be written (Permission denied)" in disk["read_only"]
        r = c.patch("/api/examples/30", json={"before": 2})
        assert r.status_code == 423 and "cannot be written" in r.json()["error"]
        monkeypatch.setattr(lock_module.os, "open", real_open)  # the folder is writable again
        assert c.get("/api/disk").json()["took_over"]
        assert c.patch("/api/examples/30", json={"before": 2}).status_code == 200
    s.close()


def test_a_second_drawover_edit_on_the_shot_says_where_it_is_open(fixed_camera_shot, capsys):

    from drawover.cli import main
    from tests.editor.test_server_process import _start

    proc, ed = _start(fixed_camera_shot)
    try:
        port = int(ed.base.rsplit(":", 1)[1])
        assert main(["edit", str(fixed_camera_shot), "--port", str(port)]) == 2  # its port: refused, with where
        err = capsys.readouterr().err
        assert f"already open in the editor at http://127.0.0.1:{port}/" in err and "--port 0" in err
        assert "open the address it printed (with its ?token=)" in err
        second, ed2 = _start(fixed_camera_shot)  # another port: opens read-only
        try:
            assert ed2.token != ed.token  # each editor its own
            assert ed2.get("/api/state", headers={"X-Drawover-Token": ed.token}).status_code == 403
            assert "open in the editor at" in ed2.get("/api/disk").json()["read_only"]
            assert ed2.patch("/api/examples/30", json={"before": 2}).status_code == 423
        finally:
            second.send_signal(signal.SIGINT)
            out, _ = second.communicate(timeout=60)
        assert "read-only" in out
        assert json.loads(lock_path(fixed_camera_shot).read_text())["pid"] == proc.pid  # the first keeps it
    finally:
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=60)
    assert not lock_path(fixed_camera_shot).exists()


# ----------------------------------------------------------------------------------------------- autosave


def test_autosave_writes_the_unsaved_state_and_uploads_after_idle(opened, fixed_camera_shot):
    session, c = opened
    safety = Safety.of(session)
    store = RecoveryStore(fixed_camera_shot)
    t = 1000.0
    safety.tick(t)
    assert not store.folder.exists()  # nothing unsaved
    c.post("/api/examples", json={"frame": 50})
    c.post("/api/examples/50/drawing", files={"file": ("mine.png", png_bytes())})
    safety.tick(t + 1)
    safety.tick(t + 1 + safety.idle_s / 2)
    assert not store.folder.exists()  # not idle long enough
    safety.tick(t + 1 + safety.idle_s + 0.1)
    rec = store.read()
    assert rec is not None and rec.doc == json.loads(json.dumps(session.doc))
    assert set(rec.drawings) == {"drawings/f0050.png"}
    assert rec.drawings["drawings/f0050.png"].read_bytes() == png_bytes()
    assert rec.base is not None and rec.base.sha256 == hashlib.sha256(fixed_camera_shot.read_bytes()).hexdigest()
    assert not list(store.folder.rglob("*.part"))
    assert not (fixed_camera_shot.parent / "drawings" / "f0050.png").exists()  # the shot folder itself is untouched
    # a later edit is written over it, whole; a save removes it
    c.patch("/api/examples/50", json={"before": 2})
    safety.tick(t + 10)
    safety.tick(t + 20)
    assert store.read().doc["examples"][1]["before"] == 2
    assert c.post("/api/save").status_code == 200
    assert not store.folder.exists()


def test_a_new_shot_is_kept_once_it_has_changes_and_offered_again(demo_source, tmp_path):
    import shutil

    glb = tmp_path / "creature.glb"
    shutil.copy(demo_source / "creature.glb", glb)
    shot = tmp_path / "creature_shot.json"
    s = Session(shot, character_path=glb)
    safety = Safety.of(s)
    safety.tick(0.0)
    safety.tick(10.0)
    assert not recovery_dir(shot).exists()  # a new shot nobody changed: nothing worth keeping
    with TestClient(create_app(s)) as c:
        c.post("/api/examples", json={"frame": 12})
    safety.tick(20.0)
    safety.tick(30.0)
    s.close()
    assert not shot.exists() and recovery_dir(shot).is_dir()
    again = Session(shot, character_path=glb)
    assert again.is_new
    with TestClient(create_app(again)) as c:
        assert c.post("/api/opened").json()["disk"]["recovery"] is not None
        st = c.post("/api/recovery", json={"action": "recover"}).json()
        assert [e["frame"] for e in st["shot"]["examples"]] == [12]
        c.post("/api/save")
    again.close()
    assert load_shot(shot).examples[0].frame == 12 and not recovery_dir(shot).exists()


def test_undoing_back_to_the_saved_state_removes_the_recovery(opened, fixed_camera_shot):
    session, c = opened
    safety = Safety.of(session)
    c.patch("/api/examples/30", json={"before": 2})
    safety.tick(0.0)
    safety.tick(10.0)
    assert recovery_dir(fixed_camera_shot).is_dir()
    c.post("/api/undo")
    safety.tick(20.0)
    assert not recovery_dir(fixed_camera_shot).exists()


def _leave_unsaved_changes(shot: Path) -> Session:
    """An editor that made changes (a new drawing frame with an upload, an ease changed), autosaved, then died."""
    s = Session(shot)
    with TestClient(create_app(s)) as c:
        c.post("/api/examples", json={"frame": 50})
        c.post("/api/examples/50/drawing", files={"file": ("mine.png", png_bytes())})
        c.patch("/api/examples/30", json={"before": 3})
        assert Safety.of(s).autosave() is not None
    doc = s.doc
    s.close()  # gives the lock back, keeps the recovery (as a crash leaves it, minus the stale lock)
    return doc


def test_recovery_is_offered_on_the_next_open_and_recovers_everything(fixed_camera_shot):
    doc = _leave_unsaved_changes(fixed_camera_shot)
    saved = fixed_camera_shot.read_bytes()
    s = Session(fixed_camera_shot)
    safety = Safety.of(s)
    assert "found unsaved changes" in safety.opening_lines()[0]
    with TestClient(create_app(s)) as c:
        st = c.post("/api/opened").json()
        offer = st["disk"]["recovery"]
        assert offer and offer["drawings"] == 1 and not offer["shot_changed_since"]
        assert not st["dirty"] and len(st["shot"]["examples"]) == 2  # nothing applied before the user says so
        r = c.patch("/api/examples/30", json={"before": 1})
        assert r.status_code == 409 and "recover" in r.json()["error"]
        st = c.post("/api/recovery", json={"action": "recover"}).json()
        assert st["dirty"] and st["disk"]["recovery"] is None
        assert json.loads(json.dumps(s.doc)) == json.loads(json.dumps(doc))
        assert c.get("/api/examples/50/drawing").content == png_bytes()
        assert fixed_camera_shot.read_bytes() == saved  # recovering writes nothing until Save
        assert c.post("/api/save").status_code == 200
    s.close()
    shot = load_shot(fixed_camera_shot)
    assert sorted(e.frame for e in shot.examples) == [30, 50, 70] and shot.examples[0].before == 3
    assert (fixed_camera_shot.parent / "drawings" / "f0050.png").read_bytes() == png_bytes()
    assert not recovery_dir(fixed_camera_shot).exists()


def test_the_terminal_says_there_are_unsaved_changes_to_recover(fixed_camera_shot):
    _leave_unsaved_changes(fixed_camera_shot)
    proc = subprocess.Popen([sys.executable, "-c", "import sys; from drawover.cli import main; "
                             "sys.exit(main(['edit', sys.argv[1], '--port', '0']))", str(fixed_camera_shot)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})  # fmt: skip
    try:
        lines = []
        while not any("http://" in ln for ln in lines):
            line = proc.stdout.readline()
            assert line, "".join(lines)
            lines.append(line)
    finally:
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=60)
    found = [ln for ln in lines if "found unsaved changes" in ln]
    assert len(found) == 1 and str(recovery_dir(fixed_camera_shot)) in found[0], lines
    # never answered: the offer stays for the next time
    assert "still in" in out and RecoveryStore(fixed_camera_shot).read() is not None


def test_discarding_the_recovery_deletes_it(fixed_camera_shot):
    _leave_unsaved_changes(fixed_camera_shot)
    s = Session(fixed_camera_shot)
    with TestClient(create_app(s)) as c:
        st = c.post("/api/recovery", json={"action": "discard"}).json()
        assert st["disk"]["recovery"] is None and not st["dirty"]
        assert not recovery_dir(fixed_camera_shot).exists()
        assert c.patch("/api/examples/30", json={"before": 1}).status_code == 200
        assert c.post("/api/recovery", json={"action": "recover"}).status_code == 409
    s.close()


# ----------------------------------------------------------------------------------------------- Ctrl+C


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_stopping_the_server_keeps_unsaved_changes_and_says_where(fixed_camera_shot, sig):
    from tests.editor.test_server_process import _start

    proc, ed = _start(fixed_camera_shot)
    try:
        assert ed.patch("/api/examples/30", json={"before": 3, "after": 4}).status_code == 200
        r = ed.post("/api/examples/30/drawing", files={"file": ("again.png", png_bytes())})
        assert r.status_code == 200
        proc.send_signal(sig)
        out, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, out
    folder = recovery_dir(fixed_camera_shot)
    lines = [ln for ln in out.splitlines() if "unsaved" in ln]
    assert len(lines) == 1 and str(folder) in lines[0], out
    rec = RecoveryStore(fixed_camera_shot).read()
    ex = rec.doc["examples"][0]
    assert (ex["frame"], ex["before"], ex["after"]) == (30, 3, 4)
    assert rec.drawings[ex["drawing"]].read_bytes() == png_bytes()
    assert load_shot(fixed_camera_shot).examples[0].before == 10  # the shot file is as it was
    assert not lock_path(fixed_camera_shot).exists()


def test_stopping_with_everything_saved_leaves_no_recovery(fixed_camera_shot):
    from tests.editor.test_server_process import _start

    proc, ed = _start(fixed_camera_shot)
    try:
        ed.patch("/api/examples/30", json={"before": 3})
        assert ed.post("/api/save").status_code == 200
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert "everything is saved" in out and not recovery_dir(fixed_camera_shot).exists()
    assert load_shot(fixed_camera_shot).examples[0].before == 3


# ----------------------------------------------------------------------------------------------- changes on disk


def _edit_file(shot: Path, **change) -> None:
    data = json.loads(shot.read_text())
    data["examples"][0].update(change)
    shot.write_text(json.dumps(data))


def test_a_changed_shot_file_is_noticed_and_reloaded(opened, fixed_camera_shot):
    session, c = opened
    assert c.get("/api/disk").json()["shot_changed"] is False
    os.utime(fixed_camera_shot, (time.time() + 5, time.time() + 5))
    assert c.get("/api/disk").json()["shot_changed"] is False  # touched, same bytes
    _edit_file(fixed_camera_shot, before=2)
    assert c.get("/api/disk").json()["shot_changed"] is True
    r = c.post("/api/save")
    assert r.status_code == 409 and "changed on disk" in r.json()["error"]
    assert load_shot(fixed_camera_shot).examples[0].before == 2  # not overwritten
    st = c.post("/api/reload", json={}).json()
    assert st["shot"]["examples"][0]["before"] == 2 and not st["dirty"] and not st["disk"]["shot_changed"]


def test_reloading_over_unsaved_changes_asks_and_undo_brings_them_back(opened, fixed_camera_shot):
    session, c = opened
    c.patch("/api/examples/30", json={"after": 1})
    _edit_file(fixed_camera_shot, before=2)
    r = c.post("/api/reload", json={})
    assert r.status_code == 409 and "unsaved" in r.json()["error"]
    assert session.doc["examples"][0]["after"] == 1
    st = c.post("/api/reload", json={"discard": True}).json()
    assert (st["shot"]["examples"][0]["before"], st["shot"]["examples"][0]["after"]) == (2, 12)
    st = c.post("/api/undo").json()
    assert (st["shot"]["examples"][0]["before"], st["shot"]["examples"][0]["after"]) == (10, 1)
    # saving anyway replaces the file's version with the editor's
    assert c.post("/api/save?force=true").status_code == 200
    assert load_shot(fixed_camera_shot).examples[0].after == 1


def test_opening_the_page_again_rereads_a_changed_file(opened, fixed_camera_shot):
    session, c = opened
    _edit_file(fixed_camera_shot, before=2)
    st = c.post("/api/opened").json()
    assert st["disk"]["reloaded"] and st["shot"]["examples"][0]["before"] == 2
    # ... but never over unsaved changes: those stay, and the change is offered
    c.patch("/api/examples/30", json={"after": 1})
    _edit_file(fixed_camera_shot, before=5)
    st = c.post("/api/opened").json()
    assert st["disk"]["shot_changed"] and st["shot"]["examples"][0]["after"] == 1 and st["dirty"]


def test_a_drawing_saved_again_on_disk_is_reloaded(opened, fixed_camera_shot):
    session, c = opened
    drawing = fixed_camera_shot.parent / "drawings" / "f0030.png"
    assert c.get("/api/disk").json()["drawings"] == []
    v = session.version
    old_ink = session._ink(30)
    snapped = c.post("/api/examples/30/snap", json={"xy": [160, 60], "side": "ink"}).json()
    drawing.write_bytes(png_bytes(rows=(58, 62)))  # the animator redraws it: one stroke at y 58..62
    disk = c.get("/api/disk").json()
    assert disk["drawings"] == [{"frame": 30, "drawing": "drawings/f0030.png"}] and disk["version"] > v
    assert c.get("/api/disk").json()["drawings"] == []  # reported once
    assert c.get("/api/examples/30/drawing").content == drawing.read_bytes()
    new_ink = session._ink(30)
    assert new_ink is not old_ink
    now = c.post("/api/examples/30/snap", json={"xy": [160, 75], "side": "ink"}).json()
    assert abs(now["xy"][1] - 60) < 2.5 and now != snapped  # snaps to the new stroke
    # saved at the wrong size: noticed, and said
    drawing.write_bytes(png_bytes(size=(200, 100), rows=(10, 12)))
    disk = c.get("/api/disk").json()
    assert "200x100" in disk["drawings"][0]["problem"]


# ----------------------------------------------------------------------------------------------- drops


def test_a_drop_goes_to_the_playhead_frame_and_makes_its_drawing_frame(opened):
    session, c = opened
    frame30 = json.dumps(session.doc["examples"][0], sort_keys=True)
    st = c.post("/api/frames/10/drawing", files={"file": ("d.png", png_bytes())}).json()
    assert st["created"] and st["drawing"] == "drawings/f0010.png"
    assert [e["frame"] for e in st["shot"]["examples"]] == [10, 30, 70]
    assert json.dumps(session.doc["examples"][1], sort_keys=True) == frame30  # frame 30 untouched
    assert c.get("/api/examples/10/drawing").content == png_bytes()
    st = c.post("/api/undo").json()  # one step takes back the drawing frame and its drawing
    assert [e["frame"] for e in st["shot"]["examples"]] == [30, 70] and not st["can_undo"]
    # a refused drawing leaves no empty drawing frame behind
    r = c.post("/api/frames/12/drawing", files={"file": ("d.png", png_bytes((100, 100)))})
    assert r.status_code == 422 and [e["frame"] for e in session.doc["examples"]] == [30, 70]


def test_replacing_a_drawing_keeps_or_clears_its_anchors_as_asked(opened):
    session, c = opened
    anchors = session.doc["examples"][0]["anchors"]
    assert len(anchors) == 12
    st = c.post("/api/frames/30/drawing", files={"file": ("d.png", png_bytes())}).json()
    assert not st["created"] and st["anchors_removed"] == 0 and session.doc["examples"][0]["anchors"] == anchors
    c.post("/api/undo")
    st = c.post("/api/frames/30/drawing?anchors=clear", files={"file": ("d.png", png_bytes())}).json()
    assert st["anchors_removed"] == 12 and session.doc["examples"][0]["anchors"] == []
    assert session.doc["examples"][0]["drawing"] == "drawings/f0030.png"  # the frame's one drawing, replaced
    assert (session.folder / "drawings" / "f0030.png").read_bytes() != png_bytes()  # on disk only when saved
    st = c.post("/api/undo").json()  # one step brings back the drawing and its anchors
    assert session.doc["examples"][0]["anchors"] == anchors and session.doc["examples"][0]["drawing"] == (
        "drawings/f0030.png") and not st["can_undo"]  # fmt: skip
    assert c.post("/api/frames/30/drawing?anchors=maybe", files={"file": ("d.png", png_bytes())}).status_code == 422


# ----------------------------------------------------------------------------------------------- one drawing file


def _strokes(n: int) -> list[bytes]:
    """The drawing after each of ``n`` pen strokes: stroke k adds a line at rows 20k.. (a PNG per stroke)."""
    out, img = [], np.full((H, W, 3), 255, np.uint8)
    for k in range(n):
        img[20 + 20 * k : 23 + 20 * k, 40:280] = 20
        buf = io.BytesIO()
        Image.fromarray(img).save(buf, format="PNG")
        out.append(buf.getvalue())
    return out


def test_pen_strokes_rewrite_the_examples_one_drawing_file_and_undo_takes_one_back(opened):
    """The pen sends each stroke as the whole drawing (POST /api/frames/F/drawing?anchors=keep, file f0040.png):
    the example keeps one file name, Save writes that one file, and Undo gives back each earlier stroke's drawing,
    before and after the Save."""
    session, c = opened
    folder = session.folder / "drawings"
    before = sorted(p.name for p in folder.iterdir())
    drawn = _strokes(3)
    for png in drawn:
        st = c.post("/api/frames/40/drawing?anchors=keep", files={"file": ("f0040.png", png)}).json()
        assert st["drawing"] == "drawings/f0040.png"  # not f0040-2.png, -3, ...
        assert c.get("/api/examples/40/drawing").content == png
    assert c.post("/api/save").status_code == 200
    assert sorted(p.name for p in folder.iterdir()) == sorted([*before, "f0040.png"])  # one new file, no others
    assert (folder / "f0040.png").read_bytes() == drawn[2]
    st = c.post("/api/undo").json()  # the third stroke taken back, after the Save
    assert c.get("/api/examples/40/drawing").content == drawn[1] and st["dirty"]
    assert (folder / "f0040.png").read_bytes() == drawn[2]  # disk changes only on Save
    c.post("/api/undo")
    assert c.get("/api/examples/40/drawing").content == drawn[0]
    assert c.post("/api/save").status_code == 200
    assert (folder / "f0040.png").read_bytes() == drawn[0]
    c.post("/api/redo")
    c.post("/api/redo")
    assert c.get("/api/examples/40/drawing").content == drawn[2]


def test_save_replaces_the_drawing_file_whole_and_undo_gives_the_disk_drawing_back(opened):
    """Frame 30's drawing is on disk; a new drawing for it replaces the file on Save by a new file moved into place
    (a hard link to the old file keeps the old bytes: nothing was written into it), and Undo after the Save shows the
    old drawing again (kept before it was replaced)."""
    session, c = opened
    path = session.folder / "drawings" / "f0030.png"
    old = path.read_bytes()
    link = session.folder / "old_link.png"
    os.link(path, link)
    new = _strokes(1)[0]
    assert c.post("/api/frames/30/drawing?anchors=keep", files={"file": ("f0030.png", new)}).status_code == 200
    assert path.read_bytes() == old  # waits for Save
    assert c.post("/api/save").status_code == 200
    assert path.read_bytes() == new and link.read_bytes() == old and path.stat().st_ino != link.stat().st_ino
    c.post("/api/undo")
    assert c.get("/api/examples/30/drawing").content == old
    assert c.get("/api/state").json()["dirty"]
    assert c.post("/api/save").status_code == 200 and path.read_bytes() == old


# ----------------------------------------------------------------------------------------------- undo after recovery


def test_undo_after_a_recovery_goes_back_through_the_steps_made_before_it(fixed_camera_shot):
    """An editor makes four steps (a drawing frame, two pen strokes, an ease), autosaves and dies. The next editor
    recovers: Undo then gives back each earlier state, with its drawing, in order, and at the end the shot file as
    it was opened; Redo comes back up to the recovered state."""
    drawn = _strokes(2)
    s = Session(fixed_camera_shot)
    seen = []  # (doc, drawing of frame 50 or None), after each step: the truth Undo must give back
    with TestClient(create_app(s)) as c:
        seen.append((json.loads(json.dumps(s.doc)), None))
        c.post("/api/examples", json={"frame": 50})
        seen.append((json.loads(json.dumps(s.doc)), None))
        for png in drawn:
            c.post("/api/frames/50/drawing?anchors=keep", files={"file": ("f0050.png", png)})
            seen.append((json.loads(json.dumps(s.doc)), png))
        c.patch("/api/examples/30", json={"before": 2})
        seen.append((json.loads(json.dumps(s.doc)), drawn[1]))
        assert Safety.of(s).autosave() is not None
    s.close()

    s = Session(fixed_camera_shot)
    safety = Safety.of(s)
    with TestClient(create_app(s)) as c:
        c.post("/api/opened")
        st = c.post("/api/recovery", json={"action": "recover"}).json()
        assert st["can_undo"]
        got = []
        while True:
            drawing = c.get("/api/examples/50/drawing")
            got.append((json.loads(json.dumps(s.doc)), drawing.content if drawing.status_code == 200 else None))
            if not c.get("/api/state").json()["can_undo"]:
                break
            c.post("/api/undo")
        assert got == seen[::-1]  # every step, in order, down to the shot file as opened
        assert not c.get("/api/state").json()["dirty"]
        while c.get("/api/state").json()["can_redo"]:
            c.post("/api/redo")
        assert json.loads(json.dumps(s.doc)) == seen[-1][0]
        assert c.get("/api/examples/50/drawing").content == drawn[1]
    safety.close()
    s.close()


def test_a_recovery_written_without_undo_steps_still_recovers_its_state(fixed_camera_shot):
    """Negative control / older recovery folders: a state.json with no undo steps recovers the state, and Undo then
    goes straight back to the shot file as opened."""
    doc = _leave_unsaved_changes(fixed_camera_shot)
    state_file = recovery_dir(fixed_camera_shot) / "state.json"
    state = json.loads(state_file.read_text())
    assert len(state["undo"]) == 3  # the three steps _leave_unsaved_changes made
    state.pop("undo"), state.pop("redo"), state.pop("pairs")
    state_file.write_text(json.dumps(state))
    opened_doc = json.loads(json.dumps(load_shot_dict(fixed_camera_shot)))
    s = Session(fixed_camera_shot)
    with TestClient(create_app(s)) as c:
        c.post("/api/opened")
        c.post("/api/recovery", json={"action": "recover"})
        assert json.loads(json.dumps(s.doc)) == json.loads(json.dumps(doc))
        c.post("/api/undo")
        assert json.loads(json.dumps(s.doc)) == opened_doc and not c.get("/api/state").json()["can_undo"]
    s.close()


def load_shot_dict(path: Path) -> dict:
    from drawover.shot import shot_to_dict

    return shot_to_dict(load_shot(path))
