"""``drawover stylize`` and ``drawover render`` write their outputs as a set (issue 14).

A real ``drawover stylize`` is stopped (SIGTERM to it, SIGINT or SIGKILL to its process group) at points of its
run: when its folder appears, when ``stylized.glb`` is written, after some frames, while ``preview.mp4`` is
encoded, once ``report.json`` is written (just before the swap), and at random times (fixed seed). After each
kill the output folder holds exactly the previous complete set (every file byte-identical: compared by hash) or
nothing, or, if the signal came after the swap, this run's own whole set (every file newer than its start); a
SIGTERM or SIGINT leaves no temporary at all, a SIGKILL only its ``.out.partial-PID-`` folder, which the next
run removes. A
shorter run after a longer one leaves none of the longer one's frames. An empty, file or foreign ``--out`` is
refused with exit status 2 and one line before the shot is read.

The shot: the demo creature at 96x72, one drawing, 12 frames (a run takes ~4 s here once numba's on-disk
cache is warm; the fixture's first run warms it).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from drawover.cli import main

LONG, SHORT = (26, 37), (28, 33)


@pytest.fixture(scope="module")
def shots(tmp_path_factory) -> dict[str, Path]:
    """The demo shot folder with ``long.json`` (frames 26..37) and ``short.json`` (28..33), one drawing each."""
    from drawover.demo.creature import build_creature
    from drawover.demo.dance import dance_animation
    from drawover.demo.run import make_demo_shot
    from drawover.io.gltf_read import load_gltf
    from drawover.io.gltf_write import write_glb

    folder = tmp_path_factory.mktemp("shot")
    creature = build_creature()
    write_glb(dataclasses.replace(creature, animations=(dance_animation(creature.skeleton),)), folder / "creature.glb")
    shot = json.loads(make_demo_shot(load_gltf(folder / "creature.glb"), folder / "creature.glb", folder,
                                     (96, 72)).read_text())  # fmt: skip
    shot["examples"] = shot["examples"][:1]  # frame 30
    paths = {}
    for name, frames in (("long", LONG), ("short", SHORT)):
        paths[name] = folder / f"{name}.json"
        paths[name].write_text(json.dumps({**shot, "frames": list(frames)}))
    warm = _stylize(paths["short"], tmp_path_factory.mktemp("warm") / "out")  # numba compiles once, on disk
    assert warm.wait(300) == 0, warm.stderr.read()
    return paths


def _stylize(shot: Path, out: Path) -> subprocess.Popen:
    args = [sys.executable, "-m", "drawover", "stylize", str(shot), "--out", str(out), "--no-progress"]
    # its own process group, so that a SIGKILL can take its ffmpeg too (as a killed terminal or container does)
    return subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True)


def _hashes(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}  # fmt: skip


def _leftovers(out: Path) -> list[str]:
    """Temporaries of ``out``: folders beside it named after it, and ``.part`` files in it."""
    beside = [p.name for p in out.parent.iterdir() if p.name.startswith(f".{out.name}.")]
    inside = [str(p.relative_to(out)) for p in out.rglob("*.part")] if out.is_dir() else []
    return sorted(beside + inside)


def _complete(out: Path, frames: tuple[int, int]) -> dict[str, str]:
    """Check ``out`` is one whole set for ``frames`` (what its report says is there, and nothing else)."""
    report = json.loads((out / "report.json").read_text())
    assert report["frames"] == list(frames)
    expected = {"report.json", report["outputs"]["glb"], report["outputs"]["preview"],
                *report["outputs"]["correspondence_images"],
                *(f"frames/{f:04d}.png" for f in range(frames[0], frames[1] + 1))}  # fmt: skip
    assert set(_hashes(out)) == expected
    return _hashes(out)


def _ours(out: Path, pid: int) -> list[str]:
    """The temporaries process ``pid`` left: ``out``'s ``.partial-PID-``/``.previous-PID-`` folders."""
    return [n for n in _leftovers(out) if f"-{pid}-" in n]


def _reached(out: Path, pid: int, point: str) -> bool:
    """Whether the stylize running as ``pid`` has reached kill point ``point``."""
    new = next(iter(out.parent.glob(f".{out.name}.partial-{pid}-*")), None)
    if new is None:
        return False
    try:
        if point == "folder":
            return True
        if point == "glb":
            return (new / "stylized.glb").exists()
        if point.startswith("frames:"):
            return len(list((new / "frames").glob("*.png"))) >= int(point[7:])
        if point == "preview-part":
            return any(new.glob(".preview.mp4.*.part"))
        if point == "report":
            return (new / "report.json").exists()
    except OSError:  # it went meanwhile
        return False
    raise AssertionError(point)


def _kill_at(shot: Path, out: Path, sig: int, point: str | float) -> tuple[str, int, float]:
    """Run stylize, send ``sig`` at ``point`` (a kill point or seconds after start).

    Returns how it ended, its PID and when it started (``time.time()``).
    """
    started = time.time()
    p = _stylize(shot, out)
    t0 = time.monotonic()
    while p.poll() is None:
        at = time.monotonic() - t0 >= point if isinstance(point, float) else _reached(out, p.pid, point)
        if at:
            if sig == signal.SIGTERM:
                os.kill(p.pid, sig)  # as `kill PID` does: drawover itself must stop its ffmpeg
            else:
                os.killpg(p.pid, sig)  # as Ctrl-C in a terminal, or a killed container: ffmpeg gets it too
            break
        time.sleep(0.002)
    code = p.wait(120)
    err = p.stderr.read()
    # -SIGTERM / -SIGINT: the signal came while Python was still importing, before drawover's handlers were in
    # place (a seeded time on a loaded machine); nothing was written then, which the caller's checks verify
    assert code in (0, -signal.SIGKILL, -signal.SIGTERM, -signal.SIGINT, 128 + signal.SIGTERM,
                    128 + signal.SIGINT), err  # fmt: skip
    if code in (-signal.SIGTERM, -signal.SIGINT):
        assert not any(out.parent.glob(f".{out.name}.partial-{p.pid}-*")), "killed by the default handler mid-run"
    assert "Traceback" not in err and err.count("\n") <= 1, err
    return ("finished first" if code == 0 else f"exit {code}"), p.pid, started


def test_a_killed_stylize_leaves_the_previous_set_or_nothing(shots, tmp_path):
    out = tmp_path / "out"
    seen = []
    # no earlier set: a kill leaves nothing
    for sig, point in ((signal.SIGTERM, "glb"), (signal.SIGKILL, "frames:3")):
        what, pid, _ = _kill_at(shots["long"], out, sig, point)
        seen.append((sig.name, point, what))
        assert not out.exists() or what == "finished first"
        if sig == signal.SIGTERM:
            assert _leftovers(out) == []
        else:
            assert _leftovers(out) == _ours(out, pid)
    # a complete long run, then kills of a shorter run at each point
    assert _stylize(shots["long"], out).wait(120) == 0
    assert _leftovers(out) == []
    previous = _complete(out, LONG)
    term, kill, ctrl_c = signal.SIGTERM, signal.SIGKILL, signal.SIGINT
    plan = [(term, "folder"), (kill, "glb"), (ctrl_c, "frames:1"), (term, "frames:5"), (kill, "preview-part"),
            (ctrl_c, "preview-part"), (term, "report"), (kill, "report")]  # fmt: skip
    rng = random.Random(14)
    plan += [((term, kill)[k % 2], round(rng.uniform(1.5, 4.5), 2)) for k in range(2)]
    for sig, point in plan:
        stale = _leftovers(out)  # of the SIGKILL before, removed by this run unless it is killed first
        what, pid, started = _kill_at(shots["short"], out, sig, point)
        if not out.exists():
            what += ", nothing left"
        elif _hashes(out) == previous:
            what += ", the previous set left"
        else:  # then it must be this run's whole set: it got through the swap (the signal came after the report)
            _complete(out, SHORT)
            oldest = min(p.stat().st_mtime for p in out.rglob("*"))
            assert oldest >= started - 0.01, f"a mix after {sig.name} at {point}"
            previous = _hashes(out)
            what += ", its own complete set left"
        mine = _ours(out, pid)
        seen.append((sig.name, point, f"{what}, {len(mine)} temporary folder(s)"))
        assert set(_leftovers(out)) - set(mine) <= set(stale), point  # nothing but folders named after a PID
        if sig == signal.SIGTERM:
            assert mine == [], point  # SIGTERM: it removed its own
        assert all(".partial-" in n or ".previous-" in n for n in mine), mine
    # the next complete run: the short set alone, none of the long run's frames, nothing left beside it
    assert _stylize(shots["short"], out).wait(120) == 0
    _complete(out, SHORT)
    assert _leftovers(out) == [] and sorted(p.name for p in tmp_path.iterdir()) == ["out"]
    print("\n" + "\n".join(f"  {s} at {p}: {w}" for s, p, w in seen))


def test_a_shorter_run_leaves_none_of_a_longer_run_s_frames(shots, tmp_path):
    out = tmp_path / "out"
    for frames, shot in ((LONG, shots["long"]), (SHORT, shots["short"])):
        code = main(["stylize", str(shot), "--out", str(out), "--no-progress"])
        assert code == 0
        _complete(out, frames)  # checks there is no other file, e.g. frames/0037.png
    assert _leftovers(out) == []


def _one_line_exit_2(capsys, argv) -> str:
    try:
        code = main(argv)
    except SystemExit as e:  # argparse refusals
        code = e.code
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and err.startswith("drawover: error:"), err
    return err


@pytest.mark.parametrize("command", ["stylize", "render"])
def test_an_empty_or_file_out_is_refused_before_the_input_is_read(tmp_path, capsys, command, monkeypatch):
    monkeypatch.chdir(tmp_path)
    missing = tmp_path / "no_such_input.glb"  # never opened: the output is checked first
    assert "--out" in _one_line_exit_2(capsys, [command, str(missing), "--out", ""])
    a_file = tmp_path / "taken.txt"
    a_file.write_text("mine")
    err = _one_line_exit_2(capsys, [command, str(missing), "--out", str(a_file)])
    assert str(a_file) in err and "is a file, not a folder" in err
    assert a_file.read_text() == "mine" and sorted(p.name for p in tmp_path.iterdir()) == ["taken.txt"]


@pytest.mark.parametrize("command", ["stylize", "render"])
def test_a_folder_of_the_user_s_files_is_refused_and_untouched(tmp_path, capsys, command):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    err = _one_line_exit_2(capsys, [command, str(tmp_path / "no_such_input.glb"), "--out", str(out)])
    assert str(out) in err and "notes.txt" in err and "did not write" in err
    assert [p.name for p in out.iterdir()] == ["notes.txt"] and sorted(p.name for p in tmp_path.iterdir()) == ["mine"]


def test_render_writes_its_folder_as_a_set(shots, tmp_path, capsys):
    out = tmp_path / "r"
    glb = shots["long"].parent / "creature.glb"
    for frames in ("0:5", "2:3"):
        args = ["--frames", frames, "--size", "32x24", "--out", str(out), "--no-progress"]
        assert main(["render", str(glb), *args]) == 0
    manifest = json.loads((out / "render.json").read_text())
    assert manifest["format"] == "drawover.render/1" and manifest["frames"] == [2, 3]
    assert sorted(_hashes(out)) == ["creature.mp4", "frames/0002.png", "frames/0003.png", "render.json"]
    assert _leftovers(out) == []
    assert f"to {out / 'frames'} and {out / 'creature.mp4'}" in capsys.readouterr().out  # the final paths
