"""``python -m benchmarks [--quick] [--out DIR] [--only SECTION ...]``: every benchmark, side by side with its peers.

Writes ``RESULTS.md`` and ``results.json`` into ``--out`` (default: this folder). ``--quick`` runs everything
at tiny sizes (a smoke test: about a minute or two); the full run is what RESULTS.md is committed from.
``--fuzz [N]`` runs only the hostile-input fuzz run (N inputs, default 20,000) and merges it the same way.
``--only`` reruns the sections named and merges them into the ``results.json`` already in ``--out`` (same
``--quick``), the other sections kept as they were; RESULTS.md then says which sections were rerun, and when.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import importlib
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
SECTIONS = ("raster", "warp", "propagate", "lines", "end_to_end", "editor", "quality", "witness", "scripts")
SCRIPTS = ("bench_raster.py", "bench_warp.py", "bench_pipeline.py", "bench_lines.py", "bench_correspond.py")
# every other benchmarks/bench_*.py that appears is run too, after these, but for those that are sections of their own
SECTION_SCRIPTS = ("bench_witness.py", "bench_editor.py")


def _fmt(x, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "—"
    if isinstance(x, int):
        return f"{x:,}"
    ax = abs(x)
    if ax >= 1000:
        return f"{x:,.0f}"
    if ax >= 100:
        return f"{x:.0f}"
    if ax >= 10:
        return f"{x:.1f}"
    if ax >= 1:
        return f"{x:.2f}"
    return f"{x:.{digits}f}"


def _ms(v, sp) -> str:
    if v is None:
        return "—"
    s = f"{_fmt(v)} ms"
    if sp is not None:
        s += f" ({_fmt(sp[0])}–{_fmt(sp[1])})"
    return s


def _speed_table(rows: list[dict]) -> list[str]:
    out = [
        "| benchmark | ours, median (min–max) | peer | peer, median (min–max) | ours / peer, median (min–max) "
        "| target | reached? | notes |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        ratio = (
            "—"
            if r["ratio"] is None
            else f"{_fmt(r['ratio'])}× ({_fmt(r['ratio_spread'][0])}–{_fmt(r['ratio_spread'][1])})"
        )
        met = {True: "yes", False: "**NO — missed**", None: ""}[r["met"]]
        if r["status"] != "ok":
            met = f"**no number: {r['status']}**" if r["target"] else f"peer: {r['status']}"
        notes = r["notes"].replace("|", "/")
        out.append(
            f"| {r['name']} | {_ms(r['value'], r['value_spread'])} | {r['peer_name'] or '—'} | "
            f"{_ms(r['peer'], r['peer_spread'])} | {ratio} | {r['target'] or '—'} | {met} | {notes} |"
        )
    return out


def _quality_md(q: dict) -> list[str]:
    from benchmarks.quality import AUTO_CONDITIONS, CONDITIONS

    s = q["summary"]
    lines = [
        "| condition | vertex error at te (% height) | over the range | chamfer at te (px) | over the range "
        "| silhouette IoU at te | over the range | fold-overs (total; cases) | cases |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for cond in CONDITIONS + AUTO_CONDITIONS:
        c = s["conditions"].get(cond)
        if c is None:
            continue
        refused = f" ({c['refused']} refused)" if c.get("refused") else ""
        lines.append(
            f"| {cond} | {_pct(c['vertex_te'])} | {_pct(c['vertex_range'])} | {_fmt_px(c['chamfer_te'])} | "
            f"{_fmt_px(c['chamfer_range'])} | {_fmt_iou(c['iou_te'])} | {_fmt_iou(c['iou_range'])} | "
            f"{c['foldovers_total']:,}; {c['cases_with_foldovers']} | {c['n']}{refused} |"
        )
    lines.append("")
    lines.append("Medians over the cases (fold-overs: summed). Claims, checked on the same cases:")
    lines.append("")
    ml = s["conditions"].get("multi-layer")
    ne = s["conditions"].get("no motion edit")
    tr = s["conditions"].get("T^R = (T^-1)^T")
    won = s["overlap_wins"] == s["overlap_cases"] and s["overlap_cases"] > 0
    lines.append(
        f"- **Multi-layer vs single-layer (Fig. 6)** — target: multi-layer beats single-layer on every overlap "
        f"case (lower vertex error on the overlap vertices at te, and no more fold-overs). Result: "
        f"{s['overlap_wins']} of {s['overlap_cases']} overlap cases (lower overlap error on "
        f"{s.get('overlap_error_wins', '?')}, no more fold-overs on {s.get('overlap_foldover_no_worse', '?')}); "
        "median overlap-vertex error "
        f"{100 * s['overlap_ml_err']:.3f} % vs {100 * s['overlap_sl_err']:.3f} % of height. "
        + ("Reached." if won else f"**Target missed** on: {', '.join(s['overlap_lost'])}.")
    )
    if ml and ne:
        lines.append(
            f"- **With vs without the motion edit (Fig. 3)** — vertex error over the range "
            f"{100 * ml['vertex_range']:.3f} % with, {100 * ne['vertex_range']:.3f} % without "
            f"(at te {100 * ml['vertex_te']:.3f} % vs {100 * ne['vertex_te']:.3f} %); chamfer over the range "
            f"{ml['chamfer_range']:.2f} vs {ne['chamfer_range']:.2f} px."
        )
    if ml and tr:
        lines.append(
            f"- **T^R = T vs T^R = (T⁻¹)ᵀ** — the two propagations differ by {100 * s['tr_diff_median']:.4f} % "
            f"of height on average over the range (median over cases; max {100 * s['tr_diff_max']:.4f} %); "
            f"vertex error over the range {100 * ml['vertex_range']:.3f} % vs {100 * tr['vertex_range']:.3f} %. "
            "The ground truth is itself carried with T, so this error favours T by construction; the "
            "difference between the two is the figure to read (the paper saw little)."
        )
    a = [s["conditions"].get(f"{n} anchors") for n in (4, 8, 16)]
    if all(a):
        lines.append(
            "- **4 / 8 / 16 anchors, no dense pairs** — vertex error at te "
            + " / ".join(f"{100 * x['vertex_te']:.3f}" for x in a)
            + " % of height, over the range "
            + " / ".join(f"{100 * x['vertex_range']:.3f}" for x in a)
            + " %; chamfer at te "
            + " / ".join(f"{x['chamfer_te']:.2f}" for x in a)
            + " px (dense pairs + 16 anchors: "
            + (f"{100 * ml['vertex_te']:.3f} %, {ml['chamfer_te']:.2f} px)." if ml else "—).")
        )
    auto = {k: s["conditions"].get(k) for k in AUTO_CONDITIONS}
    if all(auto.values()):
        full, four = auto["auto pose + auto anchors"], auto["auto pose + 4 anchors"]
        lines.append(
            "- **Automatic pose and correspondence (issue 7)** — target: the stylized frame within 2.0 px mean "
            "chamfer of the drawing with nothing given but the drawing, within 1.5 px with 4 anchors. Chamfer at te "
            f"(median): auto pose {_fmt_px(auto['auto pose']['chamfer_te'])} px (dense pairs), auto anchors "
            f"{_fmt_px(auto['auto anchors']['chamfer_te'])} px (true pose), both {_fmt_px(full['chamfer_te'])} px, "
            f"auto pose + 4 anchors {_fmt_px(four['chamfer_te'])} px (true pose and the same 4 anchors: "
            f"{_fmt_px(auto['4 anchors on the drawing']['chamfer_te'])} px); the pose fit refused "
            + ", ".join(f"{auto[k]['refused']} of {auto[k]['n'] + auto[k]['refused']} ({k})"
                        for k in AUTO_CONDITIONS if k.startswith("auto pose"))
            + f"; median time per stylize {_fmt(full.get('seconds'))} s (auto pose + auto anchors). Per case below."
        )  # fmt: skip
    lines += [
        "",
        "<details><summary>Every case (multi-layer vs single-layer at te, overlap vertices)</summary>",
        "",
        "| character | camera | te (range) | pairs given | overlap vertices | overlap err ML / SL (% h) "
        "| fold-overs ML / SL | vertex err range ML / SL / no edit (% h) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in q["cases"]:
        c = r["conditions"]
        m, si, n = c["multi-layer"], c["single-layer"], c["no motion edit"]
        lines.append(
            f"| {r['character']} | {r['camera']} | {r['te']} ({r['range'][0]}–{r['range'][1]}) | "
            f"{r['pairs_given']} | {m['overlap_vertices']} | {100 * m['vertex_te_overlap']:.3f} / "
            f"{100 * si['vertex_te_overlap']:.3f} | {m['foldovers']} / {si['foldovers']} | "
            f"{100 * m['vertex_range']:.3f} / {100 * si['vertex_range']:.3f} / {100 * n['vertex_range']:.3f} |"
        )
    lines += ["", "</details>"]
    lines += _auto_cases_md(q["cases"])
    if q.get("skipped"):
        lines += ["", "Cases skipped:", ""] + [f"- {f['case']}: {f['why']}" for f in q["skipped"]]
    if q["failures"]:
        lines += ["", "Cases that failed:", ""] + [f"- {f['case']}: {f['error']}" for f in q["failures"]]
    return lines


def _pct(x) -> str:
    return "—" if x is None or math.isnan(x) else f"{100 * x:.3f}"


def _fmt_px(x) -> str:
    return "—" if x is None or math.isnan(x) else f"{x:.2f}"


def _fmt_iou(x) -> str:
    return "—" if x is None or math.isnan(x) else f"{x:.4f}"


def _auto_cases_md(cases: list[dict]) -> list[str]:
    """Per case: chamfer at te of the automatic rows (or "refused"), beside multi-layer's."""
    from benchmarks.quality import AUTO_CONDITIONS

    cases = [r for r in cases if any(k in r["conditions"] for k in AUTO_CONDITIONS)]
    if not cases:
        return []
    out = [
        "",
        "<details><summary>Every case, automatic rows (chamfer at te, px; vertex error at te, % height)</summary>",
        "",
        "| character | camera | te | multi-layer | " + " | ".join(AUTO_CONDITIONS) + " |",
        "|---|---|---|---|" + "---|" * len(AUTO_CONDITIONS),
    ]
    for r in cases:
        c = r["conditions"]

        def cell(k, c=c):
            v = c.get(k)
            if v is None:
                return "—"
            if "refused" in v:
                return "refused"
            return f"{_fmt_px(v['chamfer_te'])}; {_pct(v['vertex_te'])} %"

        out.append(f"| {r['character']} | {r['camera']} | {r['te']} | {cell('multi-layer')} | "
                   + " | ".join(cell(k) for k in AUTO_CONDITIONS) + " |")  # fmt: skip
    return out + ["", "</details>"]


def _scripts(quick: bool) -> list[dict]:
    out = []
    extra = sorted(p.name for p in HERE.glob("bench_*.py") if p.name not in SCRIPTS + SECTION_SCRIPTS)
    for name in (*SCRIPTS, *extra):
        path = HERE / name
        if not path.is_file():
            out.append({"script": name, "status": "absent", "output": ""})
            continue
        if quick:
            out.append({"script": name, "status": "skipped in --quick", "output": ""})
            continue
        t0 = time.perf_counter()
        try:
            p = subprocess.run(
                [sys.executable, str(path)], capture_output=True, text=True, timeout=600, cwd=HERE.parent
            )
            status = "ok" if p.returncode == 0 else f"exit {p.returncode}: {p.stderr.strip()[-300:]}"
            text = p.stdout
        except subprocess.TimeoutExpired:
            status, text = "timed out after 600 s", ""
        out.append({"script": name, "status": status, "output": text, "seconds": time.perf_counter() - t0})
    return out


def write_markdown(res: dict, path: Path) -> None:
    m = res["machine"]
    v = m["versions"]
    L = [
        "# drawover benchmarks",
        "",
        f"Generated by `python -m benchmarks{' --quick' if res['quick'] else ''}` on {res['date']} in "
        f"{res['seconds'] / 60:.1f} min. Regenerate with the same command (peers: `pip install -e '.[bench]'`; "
        "EGL needs Mesa: `apt-get install libegl1 libgl1-mesa-dri libegl-mesa0`). Raw numbers: "
        "[results.json](results.json). Method and cases: the docstrings of `benchmarks/*.py`.",
        "",
        *[f"Rerun since with `--only {' '.join(u['sections'])}` on {u['date']} (those sections' figures are from "
          f"then; load average at the end {u['loadavg_end']})." for u in res.get("reruns", [])],
        *([""] if res.get("reruns") else []),  # fmt: skip
        "## Machine",
        "",
        f"- CPU: {m['cpu']}, {m['cores']} cores ({m['usable_cores']} usable, numba threads {m['numba_threads']}), "
        f"{m['memory_gb']} GB memory; Python {m['python']} on {m['platform']}",
        "- Libraries: " + ", ".join(f"{k} {val}" for k, val in v.items()),
        f"- Load average (1, 5, 15 min) at start {m['loadavg_start']}, at end {res['loadavg_end']}: other jobs "
        "shared the 2 cores, so every speed figure is a ratio measured side by side (ours and the peer "
        "alternate within each repeat) and the min–max spread over the repeats is shown.",
        "",
        "## Speed, side by side",
        "",
    ]
    L += _speed_table(res["rows"])
    not_run = [r for r in res["rows"] if r["status"] != "ok"]
    L += [
        "",
        "Peers that could not run: "
        + ("none." if not not_run else "; ".join(f"{r['name']}: {r['status']}" for r in not_run)),
    ]
    if res.get("quality"):
        L += ["", "## Quality: the paper's experiments on ground-truth cases", ""] + _quality_md(res["quality"])
    if res.get("witness"):
        from benchmarks.bench_witness import markdown

        L += ["", "## Right in 3D, not only in the drawing (issue 12): witness camera and the eased range", ""]
        L += markdown(res["witness"])
    if res.get("fuzz"):
        from benchmarks.fuzz.run import markdown as fuzz_markdown

        L += ["", "## Hostile input (issue 14): mutated files and requests, `python -m benchmarks --fuzz`", ""]
        L += fuzz_markdown(res["fuzz"])
    if res.get("scripts"):
        L += ["", "## Per-module scripts (`benchmarks/bench_*.py`, output as printed)", ""]
        for s in res["scripts"]:
            L.append(f"### {s['script']} — {s['status']}")
            if s["output"].strip():
                L += ["", "```", s["output"].rstrip(), "```"]
            L.append("")
    path.write_text("\n".join(L).rstrip() + "\n")


def _merge_into_previous(path: Path, new: dict, runners: dict) -> dict:
    """``new`` (a run of some sections) merged into the results at ``path``, when there are any of the same kind.

    Rows of the rerun speed sections are replaced (by their ``SECTION`` title, so a section that failed as a
    whole is replaced too), quality, witness and scripts replaced when rerun; the rest, the machine facts and the date
    stay the previous run's, and ``reruns`` records what was rerun and when.
    """
    if not path.is_file():
        return new
    old = json.loads(path.read_text())
    if old.get("quick") != new["quick"]:
        return new
    titles = set(runners) | {
        importlib.import_module(f"benchmarks.{mod}").SECTION for name, mod in _SPEED_MODULES.items() if name in runners
    }  # fmt: skip
    merged = dict(old)
    rows, placed = [], False
    for r in old.get("rows", []):  # the new rows where the old ones of their sections were, the table's order
        if r["section"] not in titles:
            rows.append(r)
        elif not placed:
            rows += new["rows"]
            placed = True
    merged["rows"] = rows if placed else rows + new["rows"]
    for key in ("quality", "witness", "scripts", "fuzz"):
        if key in new:
            merged[key] = new[key]
    merged.setdefault("section_seconds", {}).update(new.get("section_seconds", {}))
    merged["reruns"] = [*old.get("reruns", []), {"date": new["date"], "sections": new["sections"],
                                                 "loadavg_end": new["loadavg_end"]}]  # fmt: skip
    return merged


_SPEED_MODULES = {"raster": "speed_raster", "warp": "speed_warp", "propagate": "speed_propagate",
                  "lines": "speed_lines", "end_to_end": "end_to_end", "editor": "bench_editor"}  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="tiny sizes, a smoke test (<= 2 min)")
    ap.add_argument(
        "--out", type=Path, default=HERE, help="folder for RESULTS.md and results.json (default: benchmarks/)"
    )
    ap.add_argument("--only", nargs="*", choices=SECTIONS, default=None, help="run only these sections")
    ap.add_argument("--fuzz", nargs="?", type=int, const=20_000, default=None, metavar="N",
                    help="only the hostile-input fuzz run, N inputs over every kind (default 20,000), merged "
                    "into the results already in --out")  # fmt: skip
    ap.add_argument(
        "--from-json",
        type=Path,
        default=None,
        help="only rewrite RESULTS.md (into --out) from an existing results.json, quality summary recomputed",
    )
    args = ap.parse_args(argv)
    if args.from_json is not None:
        from benchmarks.quality import summarize

        res = json.loads(args.from_json.read_text())
        if res.get("quality"):
            res["quality"]["summary"] = summarize(res["quality"]["cases"])
        if res.get("witness"):
            from benchmarks import bench_witness

            res["witness"]["summary"] = bench_witness.summarize(res["witness"]["cases"], res["witness"]["modes"])
        args.out.mkdir(parents=True, exist_ok=True)
        if args.out.resolve() != args.from_json.resolve().parent:
            (args.out / "results.json").write_text(json.dumps(res, indent=1, default=float) + "\n")
        else:
            args.from_json.write_text(json.dumps(res, indent=1, default=float) + "\n")
        write_markdown(res, args.out / "RESULTS.md")
        print(f"rewrote {args.out / 'RESULTS.md'} from {args.from_json}")
        return 0
    sections = args.only or list(SECTIONS)
    if args.fuzz is not None:
        sections = ["fuzz"]
    args.out.mkdir(parents=True, exist_ok=True)

    from benchmarks import _util

    t0 = time.perf_counter()
    res: dict = {
        "quick": args.quick,
        "date": _dt.datetime.now().strftime("%Y-%m-%d %H:%M"),
        "machine": _util.machine(),
        "rows": [],
        "sections": sections,
    }
    runners = {name: importlib.import_module(f"benchmarks.{mod}").run for name, mod in _SPEED_MODULES.items()
               if name in sections}  # fmt: skip
    for name, fn in runners.items():
        t1 = time.perf_counter()
        print(f"[{time.perf_counter() - t0:6.0f} s] {name} ...", flush=True)
        try:
            rows = fn(args.quick)
        except Exception as exc:  # noqa: BLE001 - a broken section is a row that says so
            rows = [_util.Row(section=name, name=f"{name} (whole section)", status=f"failed: {_util.failure(exc)}")]
        for r in rows:
            print(
                f"    {r.name}: {_fmt(r.value)} {r.unit}"
                + (f" | peer {_fmt(r.peer)} | ratio {_fmt(r.ratio)}" if r.peer is not None else "")
                + (f" [{r.status}]" if r.status != "ok" else ""),
                flush=True,
            )
        res["rows"] += [r.as_dict() for r in rows]
        res.setdefault("section_seconds", {})[name] = time.perf_counter() - t1
    if "quality" in sections:
        from benchmarks import quality

        t1 = time.perf_counter()
        print(f"[{time.perf_counter() - t0:6.0f} s] quality ...", flush=True)
        res["quality"] = quality.run(args.quick)
        res.setdefault("section_seconds", {})["quality"] = time.perf_counter() - t1
    if "witness" in sections:
        from benchmarks import bench_witness

        t1 = time.perf_counter()
        print(f"[{time.perf_counter() - t0:6.0f} s] witness ...", flush=True)
        res["witness"] = bench_witness.run(args.quick)
        res.setdefault("section_seconds", {})["witness"] = time.perf_counter() - t1
    if "fuzz" in sections:
        from benchmarks.fuzz import run as fuzz

        t1 = time.perf_counter()
        print(f"[{time.perf_counter() - t0:6.0f} s] fuzz ({args.fuzz:,} inputs) ...", flush=True)
        res["fuzz"] = fuzz.run(args.fuzz)
        res.setdefault("section_seconds", {})["fuzz"] = time.perf_counter() - t1
    if "scripts" in sections:
        t1 = time.perf_counter()
        print(f"[{time.perf_counter() - t0:6.0f} s] scripts ...", flush=True)
        res["scripts"] = _scripts(args.quick)
        res.setdefault("section_seconds", {})["scripts"] = time.perf_counter() - t1
    res["seconds"] = time.perf_counter() - t0
    res["loadavg_end"] = [round(x, 2) for x in os.getloadavg()]
    took = res["seconds"]
    if args.only or args.fuzz is not None:
        res = _merge_into_previous(args.out / "results.json", res, runners)
    (args.out / "results.json").write_text(json.dumps(res, indent=1, default=float) + "\n")
    write_markdown(res, args.out / "RESULTS.md")
    print(f"wrote {args.out / 'RESULTS.md'} and {args.out / 'results.json'} in {took:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
