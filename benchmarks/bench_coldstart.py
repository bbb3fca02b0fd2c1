"""First run from an empty numba cache: ``python benchmarks/bench_coldstart.py [--skip-editor] [--kernels-only]``.

Every measurement is a fresh process with ``NUMBA_CACHE_DIR`` set to a new, empty temporary folder (so the
on-disk cache the package's own ``__pycache__`` may hold is not read), then the same command again on that
now-filled cache:

* **per-kernel compile seconds** during ``drawover demo``: a listener on numba's ``numba:compile`` event
  times each dispatcher's compilation, exclusive of the kernels it compiles inside itself (inlined helpers
  are counted in their caller), and counts the specialisations (signatures) each got;
* **end to end**, cold then warm: ``drawover demo --out DIR``; ``drawover stylize`` of a small CesiumMan shot
  (320x240, 25 frames, one ground-truth drawing: the first shot of ``bench_batch.make_shots``); the editor's
  first frame (``drawover edit SHOT`` started as a process, then ``GET /api/frame.png`` of the shot's first
  frame until the PNG comes back, timed from the process start).

Targets of issue 17: demo <= 40 s, editor first frame <= 20 s, stylize of a CesiumMan shot <= 25 s, from an
empty cache. The machine is shared: the 1-minute load average is printed beside every number. Not a test.

Experiments (environment variables read by the child process, used for the decisions in docs/performance.md):
``COLDSTART_SERIAL=1`` compiles every kernel without ``parallel=True``, ``COLDSTART_NOINLINE=1`` without
``inline="always"``, ``COLDSTART_PROFILE=1`` adds the seconds spent in each kernel called from Python
(``run_s`` in the child's JSON line; see :func:`run_cli`).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TARGETS = {"demo": 40.0, "stylize": 25.0, "editor first frame": 20.0}

# Runs one drawover command with a listener on numba's compile events; prints one JSON line at the end.
CHILD = r"""
import json, sys, time
t_start = time.perf_counter()
from numba.core import event
stack, rows = [], {}
class L(event.Listener):
    def on_start(self, ev):
        stack.append([time.perf_counter(), 0.0])
    def on_end(self, ev):
        t0, inner = stack.pop()
        dt = time.perf_counter() - t0
        if stack:
            stack[-1][1] += dt
        d = ev.data["dispatcher"]
        name = f"{d.py_func.__module__}.{d.py_func.__qualname__}"
        r = rows.setdefault(name, [0.0, 0, []])
        r[0] += dt - inner
        r[1] += 1
        r[2].append(str(ev.data.get("args")))
event.register("numba:compile", L())
import os
if os.environ.get("COLDSTART_SERIAL") or os.environ.get("COLDSTART_NOINLINE"):  # experiments: decorators changed
    import numba
    _njit = numba.njit
    def njit(*a, **k):
        if os.environ.get("COLDSTART_SERIAL"):
            k.pop("parallel", None)
        if os.environ.get("COLDSTART_NOINLINE"):
            k.pop("inline", None)
        return _njit(*a, **k)
    numba.njit = njit
run_s = {}
if os.environ.get("COLDSTART_PROFILE"):  # an experiment: seconds spent in each kernel called from Python
    import importlib
    from numba.core.registry import CPUDispatcher
    def timed(name, f):
        def g(*a):
            t0 = time.perf_counter()
            try:
                return f(*a)
            finally:
                run_s[name] = run_s.get(name, 0.0) + time.perf_counter() - t0
        return g
    for m in ("view.raster", "view.silhouettes", "view.lines", "view.toon", "view.render", "rig.skinning",
              "stylize.mba", "stylize.correspond", "stylize.pose_model", "geometry.graph"):
        mod = importlib.import_module("drawover." + m)
        disp = {k: f for k, f in vars(mod).items() if isinstance(f, CPUDispatcher)}
        inner = {n for f in disp.values() for n in f.py_func.__code__.co_names}
        for k, f in disp.items():
            if f.py_func.__module__ == mod.__name__ and k not in inner:
                setattr(mod, k, timed(f"{m}.{k}", f))
from drawover.cli import main
rc = main(sys.argv[1:])
print("COLDSTART " + json.dumps({"rc": rc, "wall": time.perf_counter() - t_start, "kernels": rows, "run_s": run_s}))
"""


def _load() -> float:
    return os.getloadavg()[0]


def _env(cache: Path) -> dict[str, str]:
    return {
        **os.environ,
        "NUMBA_CACHE_DIR": str(cache),
        "PYTHONPATH": f"{ROOT / 'src'}:{ROOT}",
        "PYTHONUNBUFFERED": "1",
    }


def run_cli(argv: list[str], cache: Path) -> dict:
    """One fresh process running ``drawover ARGV`` on numba cache ``cache``: wall seconds (process start to exit),
    the per-kernel compile seconds and counts, and the load average before it."""
    load = _load()
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-c", CHILD, *argv], env=_env(cache), capture_output=True, text=True)
    wall = time.perf_counter() - t0
    line = next((x for x in p.stdout.splitlines() if x.startswith("COLDSTART ")), None)
    if p.returncode != 0 or line is None:
        raise RuntimeError(
            f"drawover {' '.join(argv)} failed ({p.returncode}):\n{p.stdout[-2000:]}\n{p.stderr[-3000:]}"
        )
    out = json.loads(line[len("COLDSTART ") :])
    out.update(wall=wall, load=load)
    print(f"drawover {argv[0]}: {wall:.1f} s (load {load:.1f})", file=sys.stderr, flush=True)
    return out


def editor_first_frame(shot: Path, cache: Path, timeout: float = 300.0) -> dict:
    """Seconds from starting ``drawover edit SHOT`` to the first frame's PNG received, and to the URL printed."""
    import httpx

    load = _load()
    t0 = time.perf_counter()
    proc = subprocess.Popen(
        [sys.executable, "-m", "drawover.cli", "edit", str(shot), "--port", "0"],
        env=_env(cache),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        url = None
        while url is None and time.perf_counter() - t0 < timeout:
            line = proc.stdout.readline()
            if not line:
                raise RuntimeError("drawover edit exited before printing its address")
            if line.startswith("drawover editor: http://"):
                url = line.split()[2]
        t_url = time.perf_counter() - t0
        from urllib.parse import parse_qs, urlsplit

        parts = urlsplit(url)
        token = parse_qs(parts.query)["token"][0]
        base = f"{parts.scheme}://{parts.netloc}"
        with httpx.Client(base_url=base, headers={"X-Drawover-Token": token}, timeout=timeout) as c:
            while True:  # the address is printed just before the server listens
                try:
                    state = c.get("/api/state")
                    break
                except httpx.ConnectError:
                    if time.perf_counter() - t0 > timeout:
                        raise
                    time.sleep(0.05)
            first = state.json().get("frames", [0])
            frame = int(first[0]) if isinstance(first, list) and first else 0
            r = c.get("/api/frame.png", params={"frame": frame})
            if r.status_code != 200 or not r.content.startswith(b"\x89PNG"):
                raise RuntimeError(f"frame.png answered {r.status_code}: {r.text[:200]}")
        return {"url": t_url, "wall": time.perf_counter() - t0, "load": load}
    finally:
        proc.terminate()
        proc.wait(10)


def make_shot(folder: Path) -> Path:
    """The first shot of ``bench_batch.make_shots`` (built in a child process, on its own cache)."""
    code = (
        "import sys; from pathlib import Path; from benchmarks.bench_batch import make_shots; "
        "print(make_shots(Path(sys.argv[1]), 1)[0])"
    )
    p = subprocess.run(
        [sys.executable, "-c", code, str(folder)],
        env=_env(folder / "numba"),
        capture_output=True,
        text=True,
        check=True,
        cwd=ROOT,
    )
    return Path(p.stdout.strip().splitlines()[-1])


def _kernels(run: dict) -> dict[str, tuple[float, int]]:
    """Compile seconds and signatures per kernel; numba's own overloads (``np.empty``, ``min``...) as one row."""
    out: dict[str, list] = {}
    for name, (sec, n, _sigs) in run["kernels"].items():
        key = name.removeprefix("drawover.") if name.startswith("drawover.") else "(numba's own overloads)"
        r = out.setdefault(key, [0.0, 0])
        r[0] += sec
        r[1] += n
    return {k: (v[0], v[1]) for k, v in out.items()}


def _kernel_table(runs: dict[str, tuple[dict, dict]]) -> list[str]:
    """One row per kernel: per command, seconds compiling from an empty cache, signatures, compiles when warm."""
    per = {cmd: (_kernels(cold), _kernels(warm)) for cmd, (cold, warm) in runs.items()}
    names = sorted(
        {k for c, _ in per.values() for k in c}, key=lambda k: -max(c.get(k, (0, 0))[0] for c, _ in per.values())
    )
    head = "| kernel | " + " | ".join(f"{c}: compile s | {c}: signatures" for c in per) + " |"
    out = [head, "|---|" + "---|---|" * len(per)]
    for k in names:
        cells = []
        for c, _w in per.values():
            sec, n = c.get(k, (None, 0))
            cells += ["—" if sec is None else f"{sec:.2f}", str(n) if n else "—"]
        out.append(f"| {k} | " + " | ".join(cells) + " |")
    tot = []
    for c, w in per.values():
        tot += [
            f"**{sum(v[0] for v in c.values()):.1f}**",
            f"{sum(v[1] for v in c.values())} ({sum(v[1] for v in w.values())} when warm)",
        ]
    out.append("| **total** | " + " | ".join(tot) + " |")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--skip-editor", action="store_true", help="do not time the editor's first frame")
    ap.add_argument("--kernels-only", action="store_true", help="only the demo, cold and warm")
    args = ap.parse_args(argv)
    lines = [f"numba threads: {os.environ.get('NUMBA_NUM_THREADS', os.cpu_count())}, cores: {os.cpu_count()}"]
    ends: list[tuple[str, str, dict]] = []
    with tempfile.TemporaryDirectory(prefix="coldstart_") as tmp:
        tmp = Path(tmp)
        cache = tmp / "cache_demo"
        cold = run_cli(["demo", "--out", str(tmp / "demo1")], cache)
        warm = run_cli(["demo", "--out", str(tmp / "demo2")], cache)
        ends += [("demo", "cold", cold), ("demo", "warm", warm)]
        runs = {"demo": (cold, warm)}
        if not args.kernels_only:
            shot = make_shot(tmp / "shot")
            cache = tmp / "cache_stylize"
            ends.append(("stylize", "cold", run_cli(["stylize", str(shot), "--out", str(tmp / "st1")], cache)))
            ends.append(("stylize", "warm", run_cli(["stylize", str(shot), "--out", str(tmp / "st2")], cache)))
            runs["stylize"] = (ends[-2][2], ends[-1][2])
            if not args.skip_editor:
                cache = tmp / "cache_editor"
                ends.append(("editor first frame", "cold", editor_first_frame(shot, cache)))
                ends.append(("editor first frame", "warm", editor_first_frame(shot, cache)))
    lines += [
        "",
        "Seconds compiling each kernel (empty cache, fresh process), exclusive of the kernels it compiles inside "
        "itself; signatures = specialisations compiled:",
        "",
    ]
    lines += _kernel_table(runs)
    lines += [
        "",
        "End to end, fresh process (wall seconds from process start; load = 1-min load average before):",
        "",
        "| command | cache | seconds | of which compiling | load | target | met? |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, which, r in ends:
        comp = f"{sum(v[0] for v in r['kernels'].values()):.1f}" if "kernels" in r else "—"
        tgt = TARGETS[name]
        met = ("yes" if r["wall"] <= tgt else "**no**") if which == "cold" else ""
        extra = f" (address printed at {r['url']:.1f} s)" if "url" in r else ""
        lines.append(
            f"| {name}{extra} | {which} | {r['wall']:.1f} | {comp} | {r['load']:.1f} | "
            f"{f'≤ {tgt:g} s' if which == 'cold' else ''} | {met} |"
        )
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
