"""``drawover demo`` end to end: every promised file, and a change that eases in and out."""

import json

import numpy as np
from PIL import Image

from drawover.cli import main
from drawover.demo.run import EXAMPLES
from drawover.io.gltf_read import load_gltf
from drawover.rig.skinning import pose_clip


def test_demo_writes_everything_and_the_change_eases_in_and_out(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--size", "320x240", "--no-progress"]) == 0
    assert "done in" in capsys.readouterr().out
    for name in ("creature.glb", "dance.mp4", "shot.json", "stylized.glb", "preview.mp4", "report.json"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    assert len(list((out / "dance_frames").glob("*.png"))) == 97
    assert len(list((out / "frames").glob("*.png"))) == 97
    for ex in EXAMPLES:
        d = np.asarray(Image.open(out / "drawings" / f"f{ex['frame']:04d}.png"))
        assert d.shape == (240, 320, 3) and (d < 100).any() and (d > 250).mean() > 0.8  # ink on white
    report = json.loads((out / "report.json").read_text())
    for e in report["examples"]:
        assert e["residual_px_mean"] < 0.25 * e["residual_before_px_mean"]
    # the exported file: its stylized clip differs from the plain edit only around each example frame
    c = load_gltf(out / "stylized.glb")
    sty = pose_clip(c, c.clip("stylized", 24))
    morph = c.mesh.n_morph
    assert morph == len(EXAMPLES)
    w = c.clip("stylized", 24).morph_weights
    for k, ex in enumerate(EXAMPLES):
        f, b, a = ex["frame"], ex["before"], ex["after"]
        assert np.isclose(w[f, k], 1.0) and abs(w[f - b, k]) < 1e-6 and abs(w[f + a, k]) < 1e-6
        assert 0 < w[f - b // 2, k] < 1 and 0 < w[f + a // 2, k] < 1
    # with the morph weights zeroed the same file gives the motion edit alone; the difference is the
    # drawing's change, largest at the example frame and gone outside its range
    clip0 = c.clip("stylized", 24)
    plain = pose_clip(c, type(clip0)(clip0.name, clip0.fps, clip0.start_time, clip0.rotation, clip0.translation,
                                     clip0.scale, np.zeros_like(clip0.morph_weights)))  # fmt: skip
    diff = np.linalg.norm(sty - plain, axis=-1).max(axis=1)
    f, b, a = EXAMPLES[0]["frame"], EXAMPLES[0]["before"], EXAMPLES[0]["after"]
    assert diff[f] > 0.01 and diff[f - b - 1] < 1e-6 and diff[f] > diff[f - b // 2] > diff[f - b + 1]
