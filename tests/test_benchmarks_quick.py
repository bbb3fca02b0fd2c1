"""``python -m benchmarks --quick`` still runs and gives a number on every row (not how fast: that is RESULTS.md).

Peers (moderngl, pirt, trimesh) live in the ``bench`` extra and are usually absent here; their rows then
say "not installed" and still carry our own timing.
"""

import json
import math
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _number(x) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x)


def test_quick_benchmarks_give_a_number_on_every_row(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "benchmarks", "--quick", "--out", str(tmp_path)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    res = json.loads((tmp_path / "results.json").read_text())
    md = (tmp_path / "RESULTS.md").read_text()
    assert "## Speed, side by side" in md and "## Quality" in md and res["machine"]["cores"] >= 1
    sections = {r["section"] for r in res["rows"]}
    assert {
        "1. rasteriser",
        "2. warp layer",
        "3. propagation + baking",
        "4. line extraction",
        "5. end to end",
    } <= sections
    for r in res["rows"]:
        where = f"{r['section']} / {r['name']}: {r['status']}"
        assert not r["status"].startswith("failed") or r["peer_name"], where  # only a peer may fail, and says why
        if r["status"].startswith("skipped"):  # e.g. the shared assets are absent
            continue
        assert _number(r["value"]), where
        if r["status"] == "ok" and r["peer_name"]:
            assert _number(r["peer"]) and _number(r["ratio"]), where
        if r["status"] != "ok":
            assert r["status"].split(":")[0] in ("not installed", "failed"), where
    q = res["quality"]
    assert q["cases"] and not q["failures"], q["failures"]
    conds = q["summary"]["conditions"]
    assert set(conds) == {
        "multi-layer",
        "single-layer",
        "no motion edit",
        "T^R = (T^-1)^T",
        "4 anchors",
        "8 anchors",
        "16 anchors",
        "auto pose",
        "auto anchors",
        "auto pose + auto anchors",
        "auto pose + 4 anchors",
        "4 anchors on the drawing",
    }
    for name, c in conds.items():
        for k in ("vertex_te", "vertex_range", "chamfer_te", "chamfer_range", "iou_te", "iou_range"):
            assert _number(c[k]), f"{name}: {k} = {c[k]}"
        assert 0.0 <= c["iou_te"] <= 1.0
