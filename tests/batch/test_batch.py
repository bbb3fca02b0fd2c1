"""``drawover batch`` on small CesiumMan shots (320x240, a ground-truth drawing each, issue 17 part 3).

The truth each output is checked against is ``drawover stylize`` run alone on the same shot: every file of
the batch's folder (``stylized.glb``, the frames, ``preview.mp4``, the correspondence image) byte for byte,
``report.json`` aside (timings). The negative control: the other shot, whose drawing differs, differs.
The long shot's frames are split into three render chunks, rendered on both workers when the cluster
has nothing else to do. Two shots named
``shot.json`` (in folders ``a`` and ``b``) get ``OUT/shot`` and ``OUT/shot-2``, and keep them when run alone.
A shot with a bad field and one naming a missing drawing each fail with one line while the others are
written; the exit status is 2. Re-running skips up-to-date shots (their files untouched); a changed
drawing makes its shot run again.
"""

from __future__ import annotations

import contextlib
import io
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from drawover.cli import main

pytest.importorskip("distributed", reason="drawover batch needs dask[distributed] (the batch extra)")

LONG = (6, 41)  # 36 frames: three chunks of 16
SHORT = (18, 30)


@pytest.fixture(scope="module")
def shots(assets, tmp_path_factory) -> dict[str, Path]:
    """``a/shot.json`` (long) and ``b/shot.json`` (short, another pose and drawing), and two bad shots."""
    from drawover.demo.ground_truth import case_drawing, make_case, write_case
    from drawover.io.load import load_character
    from drawover.view.sequence import clip_camera

    man = load_character(assets / "CesiumMan/CesiumMan.glb")
    clip = man.clip(0, 24)
    cam = clip_camera(man, clip, "auto", 320, 240)
    root = tmp_path_factory.mktemp("shots")

    def write(folder: str, joints: dict, seed: int, frames: tuple[int, int]) -> Path:
        case = make_case(man, clip, cam, 24, 3, 3, joints)
        path = write_case(man, case, case_drawing(man, case, seed=seed), root / folder,
                          anchors=case.shot.examples[0].anchors)  # fmt: skip
        shot = json.loads(path.read_text())
        path.write_text(json.dumps({**shot, "frames": list(frames)}))
        return path

    a = write("a", {"Skeleton_torso_joint_2": (0.0, 0.35, 0.2)}, 3, LONG)
    b = write("b", {"Skeleton_arm_joint_L__4_": (0.0, 0.35, 0.45)}, 5, SHORT)
    bad_field = root / "bad_field.json"
    bad_field.write_text(json.dumps({**json.loads(b.read_text()), "fps": "fast"}))
    no_drawing = root / "a" / "no_drawing.json"  # fails on the worker, when the drawing is read
    shot = json.loads(a.read_text())
    shot["examples"][0]["drawing"] = "drawings/not_there.png"
    no_drawing.write_text(json.dumps(shot))
    return {"a": a, "b": b, "bad_field": bad_field, "no_drawing": no_drawing}


def _run(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def alone(shots, tmp_path_factory) -> dict[str, Path]:
    """``drawover stylize`` of shots a and b, each run alone: the truth."""
    folders = {}
    for name in ("a", "b"):
        folders[name] = tmp_path_factory.mktemp("alone") / name
        code, _, err = _run(["stylize", str(shots[name]), "--out", str(folders[name]), "--no-progress"])
        assert code == 0, err
    return folders


@pytest.fixture(scope="module")
def batch(shots, tmp_path_factory) -> tuple[int, str, str, Path]:
    """One batch of all four shots on a local cluster of two workers (the default cluster)."""
    out = tmp_path_factory.mktemp("batch") / "out"
    argv = ["batch", *(str(shots[k]) for k in ("a", "bad_field", "b", "no_drawing")), "--out", str(out),
            "--workers", "2", "--chunk-frames", "16", "--no-progress"]  # fmt: skip
    return (*_run(argv), out)


@pytest.fixture(scope="module")
def scheduler():
    """A running Dask scheduler with two single-threaded workers, for --scheduler."""
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        yield cluster.scheduler_address


def _files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file() and p.name != "report.json"}  # fmt: skip


def test_each_shot_is_byte_identical_to_stylize_run_alone(batch, alone):
    code, _, err, out = batch
    for name, folder in (("a", out / "shot"), ("b", out / "shot-2")):
        got, want = _files(folder), _files(alone[name])
        assert sorted(got) == sorted(want), name
        assert "stylized.glb" in got and "preview.mp4" in got
        differ = [k for k in want if got[k] != want[k]]
        assert not differ, f"shot {name}: {differ[:5]} differ from drawover stylize's"
    n_frames = LONG[1] - LONG[0] + 1
    assert len([k for k in _files(out / "shot") if k.startswith("frames/")]) == n_frames
    # negative control: b's drawing differs from a's, so do its outputs
    a, b = _files(alone["a"]), _files(out / "shot-2")
    assert a["stylized.glb"] != b["stylized.glb"]
    assert a["frames/0024.png"] != b["frames/0024.png"]
    # the long shot's frames were split into chunks (which worker ran each: the next test)
    chunks = json.loads((out / "shot" / "report.json").read_text())["batch"]["render_chunks"]
    assert [c["frames"] for c in chunks] == [[6, 21], [22, 37], [38, 41]]


def test_a_long_shots_frames_are_rendered_on_both_workers(shots, scheduler, alone, tmp_path):
    # alone on the cluster, so that no other shot's work keeps a worker busy (the scheduler would then move
    # the chunks to the free one, as it should)
    out = tmp_path / "out"
    argv = ["batch", str(shots["a"]), "--out", str(out), "--scheduler", scheduler, "--chunk-frames", "16",
            "--no-progress"]  # fmt: skip
    code, _, err = _run(argv)
    assert code == 0, err
    chunks = json.loads((out / "shot" / "report.json").read_text())["batch"]["render_chunks"]
    assert len({c["worker"] for c in chunks}) == 2, chunks
    got, want = _files(out / "shot"), _files(alone["a"])
    assert [k for k in want if got.get(k) != want[k]] == []


def test_failing_shots_are_reported_while_the_others_finish(batch, shots):
    code, printed, err, out = batch
    assert code == 2
    lines = [ln for ln in err.splitlines() if ln.strip().startswith("failed")]
    assert len(lines) == 2, err
    assert any(str(shots["bad_field"]) in ln and "fps" in ln for ln in lines), lines
    assert any(str(shots["no_drawing"]) in ln and "not_there.png" in ln for ln in lines), lines
    assert "2 written, 0 up to date, 2 failed (of 4 shots)" in printed
    assert sorted(p.name for p in out.iterdir()) == ["shot", "shot-2"]  # nothing of the failed ones, no temporaries
    for folder in ("shot", "shot-2"):
        report = json.loads((out / folder / "report.json").read_text())
        assert report["outputs"]["frames"] == len(list((out / folder / "frames").glob("*.png")))


def test_two_shots_of_one_name_keep_their_folders(batch, shots, scheduler):
    _, _, _, out = batch
    owners = {f: json.loads((out / f / "report.json").read_text())["batch"]["shot"] for f in ("shot", "shot-2")}
    assert owners == {"shot": str(shots["a"]), "shot-2": str(shots["b"])}
    before = {f: (out / f / "report.json").stat().st_mtime_ns for f in owners}
    code, printed, err = _run(["batch", str(shots["b"]), "--out", str(out), "--scheduler", scheduler, "--no-progress"])
    assert code == 0, err
    assert f"skipped {out / 'shot-2'}" in printed and "0 written, 1 up to date" in printed
    assert {f: (out / f / "report.json").stat().st_mtime_ns for f in owners} == before


def test_rerun_skips_up_to_date_shots_and_a_changed_drawing_reruns(shots, scheduler, tmp_path):
    from PIL import Image

    shutil.copytree(shots["b"].parent, tmp_path / "c")
    shot, out = tmp_path / "c" / "shot.json", tmp_path / "out"
    argv = ["batch", str(shot), "--out", str(out), "--scheduler", scheduler, "--no-progress"]
    assert _run(argv)[0] == 0
    report = out / "shot" / "report.json"
    first, glb = report.stat().st_mtime_ns, (out / "shot" / "stylized.glb").read_bytes()
    code, printed, _ = _run(argv)
    assert code == 0 and "0 written, 1 up to date" in printed
    assert report.stat().st_mtime_ns == first
    drawing = tmp_path / "c" / json.loads(shot.read_text())["examples"][0]["drawing"]
    ink = np.array(Image.open(drawing))
    moved = np.full_like(ink, 255)
    moved[:, 3:] = ink[:, :-3]  # the drawing moved 3 px to the right (the anchors still snap to its ink)
    Image.fromarray(moved).save(drawing)
    code, printed, err = _run(argv)
    assert code == 0 and "1 written, 0 up to date" in printed, err
    assert report.stat().st_mtime_ns != first
    assert (out / "shot" / "stylized.glb").read_bytes() != glb
