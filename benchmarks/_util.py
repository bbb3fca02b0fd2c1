"""Shared helpers of ``python -m benchmarks``: timing side by side, rows of the results table, machine facts."""

from __future__ import annotations

import dataclasses
import gc
import importlib
import os
import platform
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np


@dataclass
class Row:
    """One line of a results table.

    ``value``/``peer`` are medians (``*_spread`` the min and max over the repeats), ``ratio`` the median of
    the per-repeat ratios ours / peer (times) measured side by side. ``status`` is ``"ok"``, or the reason
    the row has no number (``"not installed: ..."``, ``"failed: ..."``, ``"skipped: ..."``). ``met`` is
    True / False when the row has a target, None otherwise.
    """

    section: str
    name: str
    unit: str = ""
    value: float | None = None
    value_spread: tuple[float, float] | None = None
    peer_name: str = ""
    peer: float | None = None
    peer_spread: tuple[float, float] | None = None
    ratio: float | None = None
    ratio_spread: tuple[float, float] | None = None
    target: str = ""
    met: bool | None = None
    status: str = "ok"
    n: int = 0
    notes: str = ""
    extra: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return asdict(self)


def spread(a) -> tuple[float, float]:
    a = np.asarray(a, dtype=float)
    return (float(a.min()), float(a.max()))


def time_once(fn: Callable[[], object]) -> float:
    """Wall time of one call, milliseconds."""
    t0 = time.perf_counter()
    fn()
    return (time.perf_counter() - t0) * 1e3


def side_by_side(ours: Callable[[], object], peer: Callable[[], object] | None, repeats: int, warmup: int = 1):
    """Interleave ``ours`` and ``peer`` ``repeats`` times (after ``warmup`` calls of each).

    Returns ``(ours_ms, peer_ms, ratio)`` arrays; the ratio is ours / peer per repeat, so slow phases of a
    noisy machine hit both sides of one ratio. ``peer`` None: only ours is timed.
    """
    for _ in range(warmup):
        ours()
        if peer is not None:
            peer()
    a, b = [], []
    for i in range(repeats):
        gc.collect()
        order = (0, 1) if i % 2 == 0 else (1, 0)  # alternate who goes first
        for k in order:
            if k == 0:
                a.append(time_once(ours))
            elif peer is not None:
                b.append(time_once(peer))
    a = np.array(a)
    b = np.array(b) if peer is not None else None
    return a, b, (a / b if b is not None else None)


def timed_row(section: str, name: str, ours_ms, peer_ms=None, ratio=None, **kw) -> Row:
    row = Row(
        section=section,
        name=name,
        unit="ms",
        value=float(np.median(ours_ms)),
        value_spread=spread(ours_ms),
        n=len(ours_ms),
        **kw,
    )
    if peer_ms is not None:
        row.peer, row.peer_spread = float(np.median(peer_ms)), spread(peer_ms)
        row.ratio, row.ratio_spread = float(np.median(ratio)), spread(ratio)
    return row


def stats(ms, decimals: int = 1, count: bool = False) -> str:
    """``median / min / max`` of ``ms`` (milliseconds) as the ``bench_*.py`` scripts print them, ``decimals``
    places; ``count``: ``(n=...)`` after them."""
    a = np.asarray(ms)
    f = f"7.{decimals}f"
    text = f"median {np.median(a):{f}} ms   min {a.min():{f}}   max {a.max():{f}}"
    return text + f"   (n={len(a)})" if count else text


def creature_clip_camera(width: int, height: int):
    """``(character, clip, camera)``: the demo creature with the dance as its clip 0, that clip at 24 fps and
    the clip's automatic camera at ``width`` x ``height``."""
    from drawover.demo.creature import build_creature
    from drawover.demo.dance import dance_animation
    from drawover.view.sequence import clip_camera

    c = build_creature()
    c = dataclasses.replace(c, animations=(dance_animation(c.skeleton),))
    clip = c.clip(0, 24)
    return c, clip, clip_camera(c, clip, "auto", width, height)


def have(module: str) -> bool:
    """Whether ``module`` can be found (without importing it)."""
    import importlib.util

    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False


def version(module: str) -> str:
    try:
        m = importlib.import_module(module)
    except Exception as exc:  # noqa: BLE001 - any import failure means "not available"
        return f"not installed ({type(exc).__name__})"
    return str(getattr(m, "__version__", getattr(m, "VERSION", "?")))


def machine() -> dict:
    cpu = platform.processor() or "?"
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        with open("/proc/meminfo") as f:
            mem_gb = int(f.readline().split()[1]) / 2**20
    except (OSError, ValueError, IndexError):
        mem_gb = float("nan")
    try:
        load = os.getloadavg()
    except OSError:
        load = (float("nan"),) * 3
    import numba

    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "usable_cores": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
        "numba_threads": numba.get_num_threads(),
        "memory_gb": round(mem_gb, 1),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "loadavg_start": [round(x, 2) for x in load],
        "versions": {
            m: version(m)
            for m in ("drawover", "numpy", "scipy", "numba", "moderngl", "glcontext", "pirt", "trimesh", "skimage")
        },
    }


def failure(exc: BaseException) -> str:
    text = f"{type(exc).__name__}: {exc}".strip().replace("\n", " ")
    return text[:300]
