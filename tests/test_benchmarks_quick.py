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


def test_only_merges_the_rerun_sections_into_the_previous_results(tmp_path):
    """``--only warp`` replaces the warp rows of the results already there and keeps every other section's."""
    sys.path.insert(0, str(ROOT))
    from benchmarks.__main__ import _merge_into_previous

    def row(section, name, value):
        return {"section": section, "name": name, "value": value}

    old = {"quick": False, "date": "then", "rows": [row("1. rasteriser", "fill", 1.0), row("2. warp layer", "200", 2.0),
                                                     row("2. warp layer", "2,000", 3.0)],
           "quality": {"q": 1}, "machine": {"cpu": "old"}}  # fmt: skip
    path = tmp_path / "results.json"
    path.write_text(json.dumps(old))
    new = {"quick": False, "date": "now", "rows": [row("2. warp layer", "200", 9.0)], "sections": ["warp"],
           "loadavg_end": [1.0, 1.0, 1.0], "machine": {"cpu": "new"}}  # fmt: skip
    merged = _merge_into_previous(path, new, {"warp": None})
    assert [(r["section"], r["name"], r["value"]) for r in merged["rows"]] == [
        ("1. rasteriser", "fill", 1.0),
        ("2. warp layer", "200", 9.0),
    ]
    assert merged["quality"] == {"q": 1} and merged["date"] == "then" and merged["machine"] == {"cpu": "old"}
    assert merged["reruns"] == [{"date": "now", "sections": ["warp"], "loadavg_end": [1.0, 1.0, 1.0]}]
    # a quick run is never merged into a full one
    assert _merge_into_previous(path, {**new, "quick": True}, {"warp": None})["rows"] == new["rows"]
