"""The command line: info output, one-line errors with exit status 2."""

import subprocess
import sys

import pytest

from drawover.cli import main


def test_info_lists_joints_clips_and_counts(assets, capsys):
    assert main(["info", str(assets / "Fox" / "Fox.glb")]) == 0
    out = capsys.readouterr().out
    assert "1728 vertices, 576 triangles" in out
    assert "24 joints" in out
    for clip in ("Survey", "Walk", "Run"):
        assert f"] {clip}:" in out
    assert "b_Hip_01" in out


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--clip", "Dance"], "clip 'Dance' does not exist"),
        (["--clip", "7"], "clip 7 does not exist"),
        (["--frames", "5:400"], "outside the clip's frames 0..17"),
        (["--frames", "a-b"], "is not a frame range"),
        (["--camera", "front"], "neither 'auto' nor a camera"),
    ],
)
def test_render_bad_requests_exit_2_with_one_line(assets, tmp_path, capsys, args, needle):
    code = main(["render", str(assets / "Fox" / "Fox.glb"), "--clip", "Walk", *args, "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 2, err
    assert needle in err and err.count("\n") == 1


def test_option_errors_are_one_line_exit_2():
    r = subprocess.run(
        [sys.executable, "-m", "drawover", "render", "x.glb", "--size", "big", "--out", "o"],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "--size 'big' must look like 640x480" in r.stderr
