"""``python -m benchmarks --fuzz [N]``: N mutated inputs (default 20,000) over every fuzz kind, counted by outcome.

The inputs are shared among the kinds by :data:`SHARE`; two kinds run at a time (one worker process each, 4 GB
address space, 30 s per input). The result goes into ``results.json`` under ``"fuzz"`` and into RESULTS.md's
"Hostile input" table.
"""

from __future__ import annotations

import importlib.util
import time
from concurrent.futures import ThreadPoolExecutor

from benchmarks.fuzz import OUTCOMES, run_kind

SHARE = {"gltf": 0.3, "bvh": 0.15, "shot": 0.2, "drawing": 0.15, "api": 0.2}
"""Each kind's share of the inputs."""

NAMES = {"gltf": "glTF / glb (truncations, byte flips, JSON field mutations)",
         "bvh": "BVH (nesting, sizes, numbers, truncations)",
         "shot": "shot JSON (types, ranges, huge numbers, deep nesting, odd paths)",
         "drawing": "drawings (PNG/JPEG/SVG bombs, broken chunks, deep SVG, external references)",
         "api": "editor API, every route"}  # fmt: skip


def available() -> list[str]:
    return [k for k in SHARE if importlib.util.find_spec(f"benchmarks.fuzz.{k}") is not None]


def run(n_total: int = 20_000, seed: int = 0, kinds: list[str] | None = None) -> dict:
    """Run the fuzz kinds; returns ``{"total", "seconds", "seed", "kinds": [Report.as_dict(), ...]}``."""
    kinds = kinds or available()
    weight = sum(SHARE[k] for k in kinds)
    t = time.perf_counter()

    def one(k: str) -> dict:
        rep = run_kind(k, max(1, round(n_total * SHARE[k] / weight)), seed=seed)
        print(rep.summary(), flush=True)
        return rep.as_dict()

    with ThreadPoolExecutor(2) as pool:
        reports = list(pool.map(one, kinds))
    return {"total": sum(r["total"] for r in reports), "seconds": time.perf_counter() - t, "seed": seed,
            "kinds": reports}  # fmt: skip


def markdown(res: dict) -> list[str]:
    """The RESULTS.md table of a :func:`run` result."""
    rows = ["| what | inputs | accepted | refused (one clean line / 4xx) | crashes | memory blow-ups | hangs "
            "| distinct causes |", "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in res["kinds"]:
        rows.append(f"| {NAMES.get(r['kind'], r['kind'])} | {r['total']:,} | "
                    + " | ".join(f"{r[o]:,}" for o in OUTCOMES[:5]) + f" | {r['distinct_causes']} |")  # fmt: skip
    defects = sum(r["crash"] + r["memory"] + r["hang"] for r in res["kinds"])
    rows += ["", f"{res['total']:,} inputs in {res['seconds'] / 60:.1f} min (seed {res['seed']}, 4 GB per worker, "
             f"30 s per input): {defects} defects."]  # fmt: skip
    for r in res["kinds"]:
        for c in r["causes"]:
            rows.append(f"- {r['kind']}: {c['outcome']} ×{c['count']}: {c['cause']} (e.g. {c['example']})")
    rows += [f"- {n}" for n in res.get("notes", [])]  # e.g. a kind rerun after a fix the run found
    return rows
