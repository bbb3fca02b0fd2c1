"""Fuzz kind ``bvh``: mutated BVH clips read as a character and sampled as a shot's clip.

Seeds are three real clips from the shared assets (CMU jumping jacks, Y-up; the Z-up front kick with world
positions on two joints; the zombie with mixed Euler orders), cut to their first frames so each case is
quick. Mutations: truncations, byte flips, absurd ``Frames:``/``Frame Time:``/``CHANNELS``/``OFFSET``/motion
values, line deletions and duplications, and hostile structures (deep nesting, thousands of siblings, zero
skeletons, a declared frame count far beyond the data).

The target reads the file as ``drawover render``/the editor does: :func:`drawover.io.load.load_character`
(which builds the generated body) and the shot's sampled clip (``character.clip(0, fps)``). An accepted
file must give finite numbers; anything else is a :class:`~benchmarks.fuzz.Crash`.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterator
from functools import lru_cache
from pathlib import Path

import numpy as np

from benchmarks.fuzz import ASSETS, Case, Crash, flip_bytes, truncate

KIND = "bvh"
SEEDS = (
    ("bvh_cmu_jumping_jacks/jumping_jacks.bvh", 60),
    ("bvh_cmu_135_frontkick/frontkick001.bvh", 120),
    ("bvh_animdrawings_zombie/zombie.bvh", 60),
)
SHOT_FPS = 24.0  # the shot default (drawover.io.shot.DEFAULT_FPS)
ROOT6 = "HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n"

ABSURD_NUMBERS = ("nan", "inf", "-inf", "1e308", "-1e308", "1e30", "5e-324", "0", "-0", "x", "", "1e", "0x10",
                  "9" * 400, "1_000", "--1", "1e-300")  # fmt: skip
ABSURD_COUNTS = ("0", "-1", "1e9", "999999999", "1000000000000", str(2**63), "abc", "1.5", "", "2", "-0",
                 "99999999999999999999999999")  # fmt: skip


def _cut(text: str, frames: int) -> str:
    """The clip's header and its first ``frames`` frames."""
    head, motion = re.split(r"^[ \t]*MOTION[ \t]*\r?$", text, maxsplit=1, flags=re.M)
    lines = motion.strip("\n").split("\n")
    data = [ln for ln in lines[2:] if ln.strip()][:frames]
    return f"{head}MOTION\nFrames: {len(data)}\n{lines[1].strip()}\n" + "\n".join(data) + "\n"


@lru_cache(maxsize=1)
def seeds() -> tuple[bytes, ...]:
    """The seed clips' bytes (cut to a few frames)."""
    return tuple(_cut((ASSETS / p).read_text(), n).encode() for p, n in SEEDS)


# ----------------------------------------------------------------------------------------------------------------------
# mutations: each takes (rng, seed text) and returns (label, text or bytes)




def _frames(rng, text: str):
    v = str(rng.choice(ABSURD_COUNTS + ("+1", "-1rel")))
    n = int(re.search(r"Frames:\s*(\d+)", text).group(1))
    v = str(n + 1) if v == "+1" else str(n - 1) if v == "-1rel" else v
    return f"Frames={v}", re.sub(r"Frames:\s*\d+", f"Frames: {v}", text, count=1)


def _frame_time(rng, text: str):
    v = str(rng.choice(("0", "-0.033", "nan", "inf", "1e-300", "5e-324", "1e300", "1e9", "100", "1", "x", "",
                        "0.00001", "3600")))  # fmt: skip
    return f"FrameTime={v}", re.sub(r"Frame Time:\s*\S+", f"Frame Time: {v}", text, count=1)


def _channels(rng, text: str):
    hits = list(re.finditer(r"CHANNELS (\d+)", text))
    m = hits[int(rng.integers(len(hits)))]
    v = str(rng.choice(ABSURD_COUNTS + ("7", "4")))
    return f"CHANNELS={v}", text[: m.start(1)] + v + text[m.end(1) :]


def _number_in(pattern: str, what: str):
    def mutate(rng, text: str):
        hits = list(re.finditer(pattern, text))
        m = hits[int(rng.integers(len(hits)))]
        v = str(rng.choice(ABSURD_NUMBERS))
        return f"{what}={v[:12]}", text[: m.start(1)] + v + text[m.end(1) :]

    return mutate


def _motion_value(rng, text: str):
    head, motion = text.split("MOTION", 1)
    hits = [m for m in re.finditer(r"(?<=\s)(-?\d+\.\d+)(?=\s)", motion)]
    m = hits[int(rng.integers(len(hits)))]
    v = str(rng.choice(ABSURD_NUMBERS))
    return f"value={v[:12]}", head + "MOTION" + motion[: m.start(1)] + v + motion[m.end(1) :]


def _lines(rng, text: str):
    lines = text.split("\n")
    i = int(rng.integers(len(lines)))
    op = str(rng.choice(("delete", "duplicate", "swap", "blank")))
    if op == "delete":
        del lines[i]
    elif op == "duplicate":
        lines.insert(i, lines[i])
    elif op == "swap":
        j = int(rng.integers(len(lines)))
        lines[i], lines[j] = lines[j], lines[i]
    else:
        lines[i] = ""
    return f"line-{op}", "\n".join(lines)


def _motion_block(channels: int, frames: int, frame_time: str = "0.0333333") -> str:
    row = " ".join(["0.0"] * channels)
    return f"MOTION\nFrames: {frames}\nFrame Time: {frame_time}\n" + "\n".join([row] * frames) + "\n"


def _deep(rng, _text: str):
    n = int(rng.choice((100, 1000, 5000)))
    head = ROOT6
    head += "".join(f"JOINT j{i}\n{{\nOFFSET 0 1 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n" for i in range(n))
    head += "End Site\n{\nOFFSET 0 1 0\n}\n" + "}\n" * (n + 1)
    return f"deep×{n}", head + _motion_block(6 + 3 * n, 2)


def _siblings(rng, _text: str):
    n = int(rng.choice((300, 1100, 2000)))
    head = ROOT6
    head += "".join(f"JOINT j{i}\n{{\nOFFSET {np.cos(i):.3f} {1 + np.sin(i):.3f} 0\nCHANNELS 0\n}}\n" for i in range(n))
    return f"siblings×{n}", head + "}\n" + _motion_block(6, 2)


def _declared_frames(rng, _text: str):
    v = str(rng.choice(("1000000000", "100000000", "5000000")))
    head = "HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 3 Zrotation Xrotation Yrotation\nJOINT a\n{\nOFFSET 0 10 0\n"
    head += "CHANNELS 3 Zrotation Xrotation Yrotation\nEnd Site\n{\nOFFSET 0 10 0\n}\n}\n}\n"
    return f"declared-frames={v}", head + f"MOTION\nFrames: {v}\nFrame Time: 0.03\n" + "0 0 0 0 0 0\n" * 3


def _zero_skeleton(rng, text: str):
    return "zero-offsets", re.sub(r"OFFSET\s+\S+\s+\S+\s+\S+", "OFFSET 0 0 0", text)


def _huge_offsets(rng, text: str):
    v = str(rng.choice(("1e12", "1e200", "1e-200", "1e7")))
    i = [0]

    def sub(m):
        i[0] += 1
        return f"OFFSET {v} 0 0" if i[0] % 3 == 0 else m.group(0)

    return f"offsets-mixed-{v}", re.sub(r"OFFSET\s+\S+\s+\S+\s+\S+", sub, text)


def _long_clip(rng, _text: str):
    ft = str(rng.choice(("1", "0.5", "10")))
    head = "HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n"
    head += "".join(f"JOINT j{i}\n{{\nOFFSET 0 {0.1 + i % 3} {i % 5}\nCHANNELS 0\n}}\n" for i in range(200))
    return f"long-clip-ft={ft}", head + "}\n" + _motion_block(3, 20000, ft)


MUTATIONS: tuple[tuple[float, Callable], ...] = (
    (3, truncate),
    (4, flip_bytes),
    (1, _frames),
    (1, _frame_time),
    (1, _channels),
    (1, _number_in(r"OFFSET\s+(\S+)", "OFFSET")),
    (1.5, _motion_value),
    (2, _lines),
    (0.2, _deep),
    (0.2, _siblings),
    (0.2, _declared_frames),
    (0.3, _zero_skeleton),
    (0.3, _huge_offsets),
    (0.1, _long_clip),
)


def cases(rng: np.random.Generator, n: int) -> Iterator[Case]:
    """``n`` mutated clips (reproducible from ``rng``)."""
    weights = np.array([w for w, _ in MUTATIONS])
    src = seeds()
    for _ in range(n):
        seed = src[int(rng.integers(len(src)))]
        mutate = MUTATIONS[int(rng.choice(len(MUTATIONS), p=weights / weights.sum()))][1]
        as_bytes = mutate in (truncate, flip_bytes)
        label, out = mutate(rng, seed if as_bytes else seed.decode())
        yield Case(label, out if isinstance(out, bytes) else out.encode(), ".bvh")


def target(case: Case, folder: Path) -> None:
    """Read the clip as a character (with its generated body) and sample the shot's clip."""
    from drawover.io.load import load_character

    path = case.write(folder)
    character = load_character(path)
    clip = character.clip(0, SHOT_FPS)
    mesh = character.mesh
    for name, arr in (("body positions", mesh.positions), ("rotations", clip.rotation),
                      ("translations", clip.translation)):  # fmt: skip
        if not np.isfinite(arr).all():
            raise Crash(f"accepted, but the {name} are not finite")
    if len(mesh.faces) == 0:
        raise Crash("accepted, but the generated body has no triangles")
