"""The editor previews what export writes: the preview at each drawing frame against the exported stylized.glb.

The truth is the file the user gets: ``stylized.glb`` written by :func:`drawover.stylize.run.run_shot` (what
Export and ``drawover stylize`` run), read back with the glTF reader and skinned. The preview is asked of the
editor's session as the browser asks for it. Two shots where a preview built apart from the pipeline went wrong: drawing
frames whose ease ranges reach each other's frames (the pipeline solves them against each other), and a pose left
to automatic fitting with automatic correspondences.
"""

from __future__ import annotations

import io
import json

import numpy as np
import pytest
from PIL import Image

from drawover.editor.session import Session
from drawover.io.gltf_read import load_gltf
from drawover.rig.skinning import pose_clip
from drawover.stylize.run import run_shot
from drawover.view.render import RenderStyle, render_buffers


def _exported(shot_path, out):
    """Each shot frame's vertices as the exported stylized.glb plays them ``(T, V, 3)``, and the shot's first frame."""
    res = run_shot(shot_path, out, render=False, progress=False)
    back = load_gltf(res.glb)
    first = json.loads(shot_path.read_text())["frames"][0]
    return pose_clip(back, back.clip("stylized", json.loads(shot_path.read_text())["fps"])), first


def _image(png: bytes) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGBA"), dtype=np.int16)


def _same_pixels(a: np.ndarray, b: np.ndarray) -> float:
    """Share of pixels whose colour or coverage differs by more than antialiasing does (> 64 of 255)."""
    return float(np.mean(np.abs(a - b).max(axis=2) > 64))


def _assert_preview_is(s: Session, te: int, V_file_te: np.ndarray, height: float) -> None:
    """The session's preview at ``te`` is the exported mesh there: its vertices, and its pixels as drawn."""
    err = np.abs(s.preview_vertices(te) - V_file_te).max() / height
    assert err <= 1e-5, f"frame {te}: preview {err:.2e} of the height from the exported glb"
    m = s.character.mesh
    truth = render_buffers(s.camera, V_file_te, m.faces, m.colors, RenderStyle(), weld=s.weld,
                           topology=s.topology).image.astype(np.int16)  # fmt: skip
    off = _same_pixels(_image(s.preview_png(te)), truth)
    assert off <= 0.002, f"frame {te}: {off:.2%} of the pixels differ from the export's"


@pytest.fixture
def overlapping_shot(fixed_camera_shot):
    """The demo shot traced from its anchors (its dense pairs removed), its two drawings' ease ranges reaching each
    other's frames and no further."""
    data = json.loads(fixed_camera_shot.read_text())
    e0, e1 = sorted(data["examples"], key=lambda e: e["frame"])
    gap = e1["frame"] - e0["frame"]
    for e in (e0, e1):
        e.pop("pairs", None)
    e0["before"], e0["after"] = 3, gap + 4
    e1["before"], e1["after"] = gap + 4, 3
    data["examples"] = [e0, e1]
    fixed_camera_shot.write_text(json.dumps(data))
    return fixed_camera_shot


def _drawn_over(s: Session, frame: int) -> bytes:
    """A draw-over of ``frame`` as the animator would make it: the posed lines as wobbly ink, 3 px to the right."""
    from drawover.demo.drawing import ink_drawing

    m = s.character.mesh
    V = pose_clip(s.character, s.edited(), [frame])[0]
    img = np.roll(ink_drawing(s.camera, V, m.faces, m.colors, weld=s.weld, seed=7), 3, axis=1)
    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="PNG")
    return buf.getvalue()


def test_preview_equals_the_export_where_drawing_ranges_overlap(overlapping_shot, tmp_path):
    """Two drawings solved together and a third alone in the same shot, its drawing loaded and not saved yet."""
    s = Session(overlapping_shot)
    lone = s.doc["examples"][-1]["frame"] + 12
    assert lone + 3 < s.clip.n_frames
    s.add_example(lone, 3, 3)
    s.set_auto_anchors(lone, True)
    s.set_drawing(lone, _drawn_over(s, lone))
    assert s.doc["examples"][2]["drawing"] in s.pending  # waiting to be saved: the preview reads it from there
    before_save = s.preview_vertices(lone)
    s.save()
    frames = [e["frame"] for e in s.doc["examples"]]
    V_file, first = _exported(overlapping_shot, tmp_path / "out")
    height = float(np.ptp(V_file[0][:, 1]))
    for te in frames:
        V_file_te = V_file[te - first]
        _assert_preview_is(s, te, V_file_te, height)
        alone = np.abs(s.preview_vertices(te, quick=True) - V_file_te).max() / height
        if te == lone:  # nothing else reaches it: solving it alone is the export, and the unsaved drawing was used
            assert alone <= 1e-5 and np.abs(before_save - V_file_te).max() / height <= 1e-5
            unedited = pose_clip(s.character, s.edited(), [te])[0]
            assert np.abs(unedited - V_file_te).max() / height > 1e-3  # the drawing did change it
            continue
        # negative control: this example solved alone (what a preview apart from the pipeline showed) is not it
        assert alone > 1e-3, f"frame {te}: solving alone is {alone:.2e} from the export; the test cannot tell"
    s.close()


@pytest.fixture
def automatic_shot(fixed_camera_shot):
    """The demo shot's first drawing only, with its pose and correspondences left to drawover (``"auto"``)."""
    data = json.loads(fixed_camera_shot.read_text())
    e = data["examples"][0]
    e["pose"] = "auto"
    e["anchors"] = "auto"
    e.pop("pairs", None)
    data["examples"] = [e]
    fixed_camera_shot.write_text(json.dumps(data))
    return fixed_camera_shot


def test_preview_equals_the_export_with_pose_and_correspondences_automatic(automatic_shot, tmp_path):
    s = Session(automatic_shot)
    te = s.doc["examples"][0]["frame"]
    V_file, first = _exported(automatic_shot, tmp_path / "out")
    V_file_te = V_file[te - first]
    height = float(np.ptp(V_file_te[:, 1]))
    _assert_preview_is(s, te, V_file_te, height)
    # negative control: the pose shown for drawing over (not fitted) is far from it
    shown = pose_clip(s.character, s.edited(), [te])[0]
    assert np.abs(shown - V_file_te).max() / height > 1e-3
    s.close()


def test_a_save_keeps_what_the_preview_solved(automatic_shot, monkeypatch):
    """A drawing loaded and then saved is the same drawing: the pose is not fitted again, nor the lines traced."""
    import drawover.editor.solve_cache as preview_module  # where the editor finds correspondences
    import drawover.stylize.pose_fit as pose_fit_module

    calls = {"fit": 0, "trace": 0}
    real_fit, real_find = pose_fit_module.fit_pose, preview_module.find_correspondences

    def fit(*a, **kw):
        calls["fit"] += 1
        return real_fit(*a, **kw)

    def find(*a, **kw):
        calls["trace"] += 1
        return real_find(*a, **kw)

    monkeypatch.setattr(pose_fit_module, "fit_pose", fit)
    monkeypatch.setattr(preview_module, "find_correspondences", find)
    s = Session(automatic_shot)
    te = s.doc["examples"][0]["frame"]
    s.set_drawing(te, s.drawing_file(te).read_bytes())  # loaded again: waiting to be saved
    first = s.preview_vertices(te)
    assert calls == {"fit": 1, "trace": 1}
    s.save()
    assert np.array_equal(s.preview_vertices(te), first) and calls == {"fit": 1, "trace": 1}
    # negative control: another drawing is fitted and traced again
    moved = np.roll(np.asarray(Image.open(s.drawing_file(te)).convert("RGBA")), 2, axis=1)
    buf = io.BytesIO()
    Image.fromarray(moved).save(buf, format="PNG")
    s.set_drawing(te, buf.getvalue())
    s.preview_vertices(te)
    assert calls == {"fit": 2, "trace": 2}
    s.close()
