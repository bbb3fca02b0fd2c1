"""``drawover batch`` against serial ``drawover stylize`` runs: ``python benchmarks/bench_batch.py [--repeats N]``.

Eight small CesiumMan shots (320x240, one ground-truth drawing each, a different pose edit and drawing per
shot, 13 to 48 frames) are stylized and rendered

* **serial**: one ``drawover stylize SHOT --out DIR`` process after another, as a studio runs them today;
* **batch**: one ``drawover batch SHOT... --out DIR --workers 2`` (a local cluster of two single-threaded
  worker processes; its start-up is counted);
* and, in this process on the library API (``run_batch``, the cluster started outside the timing), with one
  worker of one thread, one worker of two threads and two workers of one thread: which layout suits 2 cores.

Both commands run once first, untimed, so that numba's on-disk cache is warm for every run. Every batch
folder is checked byte for byte against the serial one (``report.json`` aside) before anything is printed.
Prints the wall times (median, min-max over ``--repeats``), the ratio batch / serial, and the load average
before and after (the machine is shared: read the times with it). Not a test.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT / "src") not in sys.path:
    sys.path.insert(0, str(ROOT / "src"))

ASSETS = ROOT.parent / "shared" / "assets"
JOINTS = ("Skeleton_torso_joint_2", "Skeleton_arm_joint_L__4_", "Skeleton_arm_joint_R__2_", "leg_joint_L_2")
TARGET = "batch on 2 workers faster than serial stylize runs (ratio < 1; 2 cores: at best about 0.5)"


def make_shots(folder: Path, n: int = 8) -> list[Path]:
    """``n`` CesiumMan shots ``shot_K.json``, each with its own pose edit, drawing and frame range."""
    import json as _json

    from drawover.demo.ground_truth import case_drawing, make_case, write_case
    from drawover.io.load import load_character
    from drawover.view.sequence import clip_camera

    man = load_character(ASSETS / "CesiumMan/CesiumMan.glb")
    clip = man.clip(0, 24)
    cam = clip_camera(man, clip, "auto", 320, 240)
    shots = []
    for k in range(n):
        rv = (0.0, 0.15 + 0.05 * k, 0.1 + 0.03 * k)
        case = make_case(man, clip, cam, 24, 3, 3, {JOINTS[k % len(JOINTS)]: rv})
        path = write_case(man, case, case_drawing(man, case, seed=k), folder / f"s{k}",
                          anchors=case.shot.examples[0].anchors)  # fmt: skip
        shot = _json.loads(path.read_text())
        half = 6 + 3 * k  # 13 to 48 frames around the drawing (the clip has 48)
        shot["frames"] = [max(0, 24 - half), min(clip.n_frames - 1, 24 + half)]
        named = folder / f"shot_{k}.json"
        named.write_text(_json.dumps(shot).replace('"drawings/', f'"s{k}/drawings/'))
        shots.append(named)
    return shots


def _drawover(*args: str) -> float:
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "drawover", *args, "--no-progress"], capture_output=True, text=True,
                       env={**os.environ, "PYTHONPATH": str(ROOT / "src")})  # fmt: skip
    if p.returncode != 0:
        raise SystemExit(f"drawover {' '.join(args)} failed: {p.stderr.strip()[-500:]}")
    return time.perf_counter() - t0


def serial(shots: list[Path], out: Path) -> float:
    return sum(_drawover("stylize", str(s), "--out", str(out / s.stem)) for s in shots)


def batch(shots: list[Path], out: Path, workers: int = 2) -> float:
    return _drawover("batch", *map(str, shots), "--out", str(out), "--workers", str(workers))


def in_process(shots: list[Path], out: Path, workers: int, threads: int) -> float:
    """``run_batch`` on a local cluster started beforehand (its start-up not counted)."""
    from distributed import Client, LocalCluster

    from drawover.batch.runner import BatchSettings, run_batch

    with LocalCluster(n_workers=workers, threads_per_worker=threads, processes=True, dashboard_address=None) as c:
        with Client(c) as client:
            client.run(lambda: __import__("drawover.stylize.run"))  # imports, not timed
            t0 = time.perf_counter()
            outcomes = run_batch(shots, out, client, BatchSettings(progress=False), say=lambda line: None)
            dt = time.perf_counter() - t0
    if any(o.status != "ok" for o in outcomes):
        raise SystemExit(f"batch failed: {[o.message for o in outcomes if o.status != 'ok']}")
    return dt


def same_outputs(a: Path, b: Path) -> int:
    """Number of files compared; raises if any differs."""
    n = 0
    for p in sorted(a.rglob("*")):
        if p.is_file() and p.name != "report.json":
            q = b / p.relative_to(a)
            if not q.is_file() or q.read_bytes() != p.read_bytes():
                raise SystemExit(f"batch output {q} differs from drawover stylize's {p}")
            n += 1
    return n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--layouts", action=argparse.BooleanOptionalAction, default=True,
                    help="also time the in-process worker layouts")  # fmt: skip
    args = ap.parse_args()
    if not (ASSETS / "CesiumMan/CesiumMan.glb").is_file():
        print(f"skipped: {ASSETS} is absent")
        return
    os.environ.setdefault("DASK_LOGGING__DISTRIBUTED", "error")
    work = Path(tempfile.mkdtemp(prefix="bench_batch-"))
    try:
        shots = make_shots(work / "shots")
        frames = [json.loads(s.read_text())["frames"] for s in shots]
        load0 = os.getloadavg()
        serial(shots[:1], work / "warm_s")  # numba's on-disk cache, warm for both
        batch(shots[:1], work / "warm_b")
        times: dict[str, list[float]] = {"serial": [], "batch": []}
        layouts = {}
        for r in range(args.repeats):  # interleaved, so that each sees the same load (the machine is shared)
            times["serial"].append(serial(shots, work / f"serial{r}"))
            times["batch"].append(batch(shots, work / f"batch{r}"))
            if r == 0 and args.layouts:
                for workers, threads in ((2, 1), (1, 2), (1, 1)):
                    layouts[f"{workers} worker(s) x {threads} thread(s)"] = in_process(
                        shots, work / f"layout{workers}x{threads}", workers, threads)  # fmt: skip
        compared = sum(same_outputs(work / "serial0" / s.stem, work / "batch0" / s.stem) for s in shots)
        load1 = os.getloadavg()
    finally:
        shutil.rmtree(work, ignore_errors=True)
    _print(times, layouts, frames, compared, load0, load1)


def _print(times, layouts, frames, compared, load0, load1) -> None:
    def cell(v: list[float]) -> str:
        return f"{statistics.median(v):.1f} s ({min(v):.1f}–{max(v):.1f})"

    ratios = [b / s for b, s in zip(times["batch"], times["serial"], strict=True)]
    n_frames = sum(b - a + 1 for a, b in frames)
    print(f"8 CesiumMan shots, 320x240, {n_frames} frames in all ({min(b - a + 1 for a, b in frames)}–"
          f"{max(b - a + 1 for a, b in frames)} per shot), {len(times['serial'])} repeat(s); {compared} output files "
          "of the batch identical to the serial runs' (report.json aside)")  # fmt: skip
    print(f"load average (1, 5, 15 min): before {', '.join(f'{x:.2f}' for x in load0)}; "
          f"after {', '.join(f'{x:.2f}' for x in load1)} on {os.cpu_count()} cores")  # fmt: skip
    print()
    print("| run | wall, median (min–max) | ratio to serial, median (min–max) |")
    print("|---|---|---|")
    print(f"| serial: 8 × `drawover stylize` | {cell(times['serial'])} | 1 |")
    print(f"| `drawover batch --workers 2` (cluster start-up included) | {cell(times['batch'])} | "
          f"{statistics.median(ratios):.2f}× ({min(ratios):.2f}–{max(ratios):.2f}) |")  # fmt: skip
    for name, dt in layouts.items():
        print(f"| run_batch on a started cluster of {name} | {dt:.1f} s | {dt / times['serial'][0]:.2f}× (to the "
              "serial run just before) |")  # fmt: skip
    met = statistics.median(ratios) < 1.0
    print()
    print(f"target: {TARGET}: {'reached' if met else 'NOT reached'}")


if __name__ == "__main__":
    main()
