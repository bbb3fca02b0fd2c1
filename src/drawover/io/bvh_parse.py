"""The BVH text: hierarchy and motion block parsed into nodes and a ``(T, C)`` table, every size checked first.

:func:`parse_bvh` is the text layer under :func:`drawover.io.bvh.read_bvh`; it decides nothing about units,
axes or rest poses. A hostile file is refused with one :class:`~drawover.errors.BadFileError` line before
memory is taken for it:

- the file is at most :data:`MAX_FILE_BYTES`; the hierarchy at most :data:`MAX_NODES` nodes (joints and
  End Sites), parsed without recursion (a chain thousands of joints deep is just a long chain);
- ``Frames:`` is a whole number (checked as text before conversion) equal to the frames the motion block
  holds, counted on arrays the size of the file before any of the declared size is made; ``Frame Time:``
  lies in [:data:`MIN_FRAME_TIME`, :data:`MAX_FRAME_TIME`] seconds; the clip's length times its node
  count is at most :data:`MAX_NODE_SECONDS` (what sampling it for a shot costs);
- every OFFSET and channel value is finite and within :data:`MAX_ABS_VALUE` file units (or degrees).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from drawover.errors import file_error

__all__ = ["MAX_ABS_VALUE", "MAX_FILE_BYTES", "MAX_FRAME_TIME", "MAX_NODES", "MAX_NODE_SECONDS",
           "MIN_FRAME_TIME", "ParsedBvh", "parse_bvh"]  # fmt: skip

#: Largest BVH file read (an hour of 60-joint capture at 120 fps is about 600 MB; split longer takes).
MAX_FILE_BYTES = 128 * 2**20
#: Most nodes (ROOT/JOINT and End Site blocks) in a hierarchy.
MAX_NODES = 1024
#: Frame Time bounds, seconds (10,000 fps to 1 fps).
MIN_FRAME_TIME, MAX_FRAME_TIME = 1e-4, 1.0
#: Longest clip times node count, seconds (a 60-joint skeleton for 55 minutes; sampled at 24 fps, ~400 MB).
MAX_NODE_SECONDS = 200_000.0
#: Largest magnitude of an OFFSET or channel value (file units or degrees).
MAX_ABS_VALUE = 1e7

_CHANNEL_SPELLING = {
    "xposition": "Xposition",
    "yposition": "Yposition",
    "zposition": "Zposition",
    "xrotation": "Xrotation",
    "yrotation": "Yrotation",
    "zrotation": "Zrotation",
}
# words a node can take: JOINT name { OFFSET x y z CHANNELS 6 a b c d e f } and End Site { OFFSET x y z };
# names of a few words each
_MAX_TOKENS = 40 * MAX_NODES


@dataclass
class Node:
    """One ROOT/JOINT or End Site block."""

    name: str
    parent: int
    offset: np.ndarray  # (3,) file units
    line: int
    is_joint: bool
    channels: list[str] = field(default_factory=list)  # canonical spelling
    column: int = 0  # first motion column


@dataclass(frozen=True)
class ParsedBvh:
    """What the text of a BVH file holds.

    Attributes
    ----------
    nodes : list of Node
        In file order (``parent < index``), End Sites included.
    names : tuple of str
        Unique node names (a repeated name gets ``_1``, ``_2``...; End Sites are ``<parent>_end``).
    columns : tuple of (str, str)
        Node name and channel name of every motion column.
    n_frames : int
    frame_time : float
        Seconds per frame, ``1/n`` when the written value is a rounded ``1/n``.
    frame_time_written : float
    values : (T, C) float64
        The motion block, file units and degrees.
    """

    nodes: list[Node]
    names: tuple[str, ...]
    columns: tuple[tuple[str, str], ...]
    n_frames: int
    frame_time: float
    frame_time_written: float
    values: np.ndarray


# ----------------------------------------------------------------------------------------------------------------------
# hierarchy


class _Tokens:
    """Whitespace tokens of the hierarchy with their 1-based line numbers (at most :data:`_MAX_TOKENS`)."""

    def __init__(self, path: Path, text: str) -> None:
        self.path = path
        self.items: list[tuple[str, int]] = []
        line, last = 1, 0
        for m in re.finditer(r"\S+", text):  # lazily: a MOTION-less file may be megabytes of numbers
            line += text.count("\n", last, m.start())
            last = m.start()
            if len(self.items) >= _MAX_TOKENS:
                raise file_error(
                    path,
                    f"line {line}: the HIERARCHY goes on past {_MAX_TOKENS} words (more than {MAX_NODES} joints, "
                    "or no MOTION section)",
                    f"a BVH skeleton has at most {MAX_NODES} joints and End Sites; re-export the file",
                )
            self.items.append((m.group(), line))
        self.pos = 0

    def peek(self) -> tuple[str, int] | None:
        return self.items[self.pos] if self.pos < len(self.items) else None

    def take(self, what: str) -> tuple[str, int]:
        item = self.peek()
        if item is None:
            last = self.items[-1][1] if self.items else 1
            raise file_error(
                self.path,
                f"the HIERARCHY ends after line {last} while {what} was expected",
                "the file is truncated or a '}' is missing; re-export it",
            )
        self.pos += 1
        return item

    def expect(self, word: str, what: str) -> int:
        tok, line = self.take(what)
        if tok != word:
            raise file_error(self.path, f"line {line}: expected {what} but found {tok!r}", "re-export the file")
        return line

    def rest_of_line(self, line: int) -> list[str]:
        out = []
        while (item := self.peek()) is not None and item[1] == line and item[0] != "{":
            out.append(item[0])
            self.pos += 1
        return out


def _parse_floats(path: Path, toks: _Tokens, n: int, keyword: str) -> np.ndarray:
    vals = []
    for _ in range(n):
        tok, line = toks.take(f"a number after {keyword}")
        try:
            v = float(tok)
        except ValueError:
            raise file_error(
                path, f"line {line}: {keyword} needs {n} numbers but has {tok!r}", "fix the line"
            ) from None
        if not np.isfinite(v):
            raise file_error(path, f"line {line}: {keyword} has a non-finite value {tok!r}", "fix the line")
        if abs(v) > MAX_ABS_VALUE:
            raise file_error(
                path,
                f"line {line}: {keyword} value {tok!r} is beyond {MAX_ABS_VALUE:g} file units",
                "the file is corrupt; re-export it",
            )
        vals.append(v)
    return np.array(vals)


def _parse_channels(path: Path, toks: _Tokens, line: int) -> list[str]:
    count_tok, count_line = toks.take("the channel count after CHANNELS")
    names = toks.rest_of_line(count_line)
    try:
        count = int(count_tok)
    except ValueError:
        raise file_error(
            path, f"line {line}: CHANNELS count {count_tok!r} is not a whole number", "write e.g. 'CHANNELS 3 ...'"
        ) from None
    if count < 0 or count > 6 or count != len(names):
        raise file_error(
            path,
            f"line {line}: bad CHANNELS count {count} with {len(names)} channel names {names[:7]}",
            "a joint has 3 (rotations) or 6 (positions and rotations) channels and the count must match the names",
        )
    canon = []
    for nm in names:
        key = nm.lower()
        if key not in _CHANNEL_SPELLING:
            raise file_error(
                path,
                f"line {line}: unknown channel {nm[:40]!r}",
                "channels are Xposition Yposition Zposition Xrotation Yrotation Zrotation",
            )
        canon.append(_CHANNEL_SPELLING[key])
    if len(set(canon)) != len(canon):
        raise file_error(path, f"line {line}: a channel is listed twice in {names}", "list each channel once")
    return canon


def _add_node(path: Path, nodes: list[Node], node: Node) -> int:
    if len(nodes) >= MAX_NODES:
        raise file_error(
            path,
            f"line {node.line}: the HIERARCHY has more than {MAX_NODES} joints and End Sites",
            f"a BVH skeleton may have at most {MAX_NODES}; re-export a simpler skeleton",
        )
    nodes.append(node)
    return len(nodes) - 1


@dataclass
class _Open:
    """A ROOT/JOINT block whose '}' has not been read yet."""

    index: int
    keyword: str
    line: int
    have_offset: bool = False


def _open_node(path: Path, toks: _Tokens, nodes: list[Node], parent: int, keyword: str, line: int) -> _Open:
    name_toks = toks.rest_of_line(line)
    if not name_toks:
        raise file_error(path, f"line {line}: {keyword} has no name", f"write '{keyword} <name>'")
    index = _add_node(path, nodes, Node(" ".join(name_toks)[:200], parent, np.zeros(3), line, True))
    toks.expect("{", f"'{{' after {keyword} {nodes[index].name}")
    return _Open(index, keyword, line)


def _parse_root(path: Path, toks: _Tokens, nodes: list[Node], line: int) -> None:
    """One ROOT block and everything in it, with an explicit stack of open blocks (no recursion)."""
    stack = [_open_node(path, toks, nodes, -1, "ROOT", line)]
    while stack:
        top = stack[-1]
        node = nodes[top.index]
        tok, tline = toks.take(f"OFFSET, CHANNELS, JOINT, End Site or '}}' in {node.name}")
        if tok == "OFFSET":
            node.offset = _parse_floats(path, toks, 3, "OFFSET")
            top.have_offset = True
        elif tok == "CHANNELS":
            node.channels = _parse_channels(path, toks, tline)
        elif tok == "JOINT":
            stack.append(_open_node(path, toks, nodes, top.index, "JOINT", tline))
        elif tok == "End":
            toks.expect("Site", "'Site' after 'End'")
            toks.expect("{", "'{' after End Site")
            toks.expect("OFFSET", "OFFSET in End Site")
            offset = _parse_floats(path, toks, 3, "OFFSET")
            toks.expect("}", "'}' closing End Site")
            _add_node(path, nodes, Node(f"{node.name}_end", top.index, offset, tline, False))
        elif tok == "}":
            if not top.have_offset:
                raise file_error(
                    path, f"line {top.line}: {top.keyword} {node.name} has no OFFSET", "add 'OFFSET x y z'"
                )
            stack.pop()
        else:
            raise file_error(
                path,
                f"line {tline}: unknown keyword {tok[:40]!r} in joint {node.name}",
                "expected OFFSET, CHANNELS, JOINT, End Site or '}'; re-export the file",
            )


def _parse_hierarchy(path: Path, text: str) -> list[Node]:
    toks = _Tokens(path, text)
    first = toks.peek()
    if first is None:
        raise file_error(path, "the file is empty", "export the motion again")
    if first[0] != "HIERARCHY":
        raise file_error(
            path,
            f"line {first[1]}: no HIERARCHY section (the file starts with {first[0][:40]!r})",
            "this is not a BVH file; a BVH file starts with 'HIERARCHY'",
        )
    toks.take("HIERARCHY")
    nodes: list[Node] = []
    while toks.peek() is not None:
        tok, line = toks.take("ROOT")
        if tok != "ROOT":
            raise file_error(
                path,
                f"line {line}: unknown keyword {tok[:40]!r} where ROOT or MOTION was expected",
                "re-export the file",
            )
        _parse_root(path, toks, nodes, line)
    if not nodes:
        raise file_error(path, "the HIERARCHY has no ROOT joint", "re-export the file")
    return nodes


def _unique_names(nodes: list[Node]) -> tuple[str, ...]:
    seen: dict[str, int] = {}
    out = []
    for n in nodes:  # hierarchy loop over nodes
        name = n.name
        while name in seen:  # a made-up name may itself be taken ("a", "a", "a_2")
            seen[n.name] += 1
            name = f"{n.name}_{seen[n.name]}"
        seen.setdefault(name, 0)
        out.append(name)
    return tuple(out)


# ----------------------------------------------------------------------------------------------------------------------
# motion

_FRAMES_RE = re.compile(r"^\s*Frames\s*:\s*(\S*)\s*$", re.IGNORECASE)
_FRAME_TIME_RE = re.compile(r"^\s*Frame\s*Time\s*:\s*(\S*)\s*$", re.IGNORECASE)
_WHITESPACE = np.zeros(256, dtype=bool)
_WHITESPACE[[9, 10, 11, 12, 13, 32]] = True


def _snap_frame_time(text: str, value: float) -> float:
    """``1/n`` when ``text`` is ``1/n`` rounded to its written digits, else ``value``."""
    n = round(1.0 / value)
    if n < 1:
        return value
    mantissa = text.lower().split("e")[0]
    decimals = len(mantissa.split(".")[1]) if "." in mantissa and "e" not in text.lower() else None
    tol = 0.5 * 10.0 ** (-decimals) if decimals is not None else 1e-6 * value
    return 1.0 / n if abs(value - 1.0 / n) <= tol * (1 + 1e-9) else value


def _parse_motion_header(path: Path, lines: list[str], base: int) -> tuple[int, float, float, int]:
    """Frames, frame time (used, written) and the index of the first data line.

    ``lines[0]`` is the MOTION line, at 1-based line number ``base`` of the file.
    """
    i = 1
    found: list[tuple[str, int]] = []
    while i < len(lines) and len(found) < 2:  # two header lines (blank lines skipped)
        if lines[i].strip():
            found.append((lines[i], i))
        i += 1
    if not found:
        raise file_error(path, f"line {base}: MOTION has no 'Frames:' line", "add 'Frames: <count>'")
    m = _FRAMES_RE.match(found[0][0])
    if m is None:
        raise file_error(
            path, f"line {base + found[0][1]}: expected 'Frames: <count>' after MOTION", "add the Frames line"
        )
    count = m.group(1)
    if not re.fullmatch(r"[+-]?\d{1,18}", count):  # a whole number, checked before int() (no 1e9, no 400 digits)
        raise file_error(
            path, f"line {base + found[0][1]}: Frames count {count[:40]!r} is not a whole number", "fix the Frames line"
        )
    n_frames = int(count)
    if n_frames < 1:
        raise file_error(
            path, f"line {base + found[0][1]}: Frames is {n_frames}; the file has no motion", "export frames"
        )
    if len(found) < 2 or (m2 := _FRAME_TIME_RE.match(found[1][0])) is None:
        where = base + found[1][1] if len(found) > 1 else base + found[0][1] + 1
        raise file_error(
            path, f"line {where}: missing 'Frame Time: <seconds>' after Frames", "add e.g. 'Frame Time: 0.0333333'"
        )
    text = m2.group(1)
    try:
        written = float(text) if len(text) <= 40 else float("nan")
    except ValueError:
        written = float("nan")
    if not (np.isfinite(written) and MIN_FRAME_TIME <= written <= MAX_FRAME_TIME):
        raise file_error(
            path,
            f"line {base + found[1][1]}: Frame Time {text[:40]!r} must be a positive number of seconds, "
            f"{MIN_FRAME_TIME:g} to {MAX_FRAME_TIME:g}",
            "write e.g. 'Frame Time: 0.0333333' for 30 fps",
        )
    return n_frames, _snap_frame_time(text, written), written, found[1][1] + 1


def _check_clip_length(path: Path, n_frames: int, frame_time: float, n_nodes: int) -> None:
    """Refuse a clip too long to sample for a shot, before its values are parsed.

    (That ``Frames:`` is the number of frames present is checked by :func:`_parse_motion` on arrays the
    size of the file, before any array of the declared size is made.)
    """
    seconds = (n_frames - 1) * frame_time
    if seconds * n_nodes > MAX_NODE_SECONDS:
        raise file_error(
            path,
            f"'Frames: {n_frames}' at {frame_time:g} s is a clip {seconds:.6g} s long with {n_nodes} joints and "
            f"End Sites, over the limit of {MAX_NODE_SECONDS:g} joint-seconds",
            "cut the take into shorter clips",
        )


def _parse_motion(path: Path, data: str, first_line: int, n_frames: int, columns: list[tuple[str, str]]) -> np.ndarray:
    """Channel values ``(T, C)`` float64 from the text after ``Frame Time:``, in one vectorised pass."""
    n_ch = len(columns)
    raw = data.encode("utf-8", "replace")
    b = np.frombuffer(raw, dtype=np.uint8)
    ws = _WHITESPACE[b]
    starts = ~ws & np.concatenate([[True], ws[:-1]]) if len(b) else np.zeros(0, bool)
    line_of_byte = np.cumsum(b == 10, dtype=np.int32) - (b == 10)
    n_lines = int(line_of_byte[-1]) + 1 if len(b) else 0
    per_line = np.bincount(line_of_byte[starts], minlength=n_lines)
    frame_lines = np.flatnonzero(per_line)
    counts = per_line[frame_lines]
    bad = np.flatnonzero(counts != n_ch)
    if len(bad):
        k = int(bad[0])
        c = int(counts[k])
        problem = "too few" if c < n_ch else "too many"
        raise file_error(
            path,
            f"frame {k} (line {first_line + int(frame_lines[k])}) has {problem} channel values: {c} where the "
            f"HIERARCHY declares {n_ch}",
            "the file is truncated or corrupt; re-export it" if c < n_ch else "re-export the file",
        )
    if len(frame_lines) != n_frames:
        raise file_error(
            path,
            f"'Frames: {n_frames}' but the MOTION block holds {len(frame_lines)} frames",
            f"set 'Frames: {len(frame_lines)}' if the data is complete, or re-export the file",
        )
    tokens = raw.split()
    try:
        values = np.array(tokens, dtype=np.float64)
    except ValueError:
        for i, tok in enumerate(tokens):  # error path only: find the first bad value to name it
            try:
                float(tok)
            except ValueError:
                k, c = divmod(i, n_ch)
                raise file_error(
                    path,
                    f"frame {k} (line {first_line + int(frame_lines[k])}): value {tok[:40].decode(errors='replace')!r} "
                    f"of {columns[c][0]} {columns[c][1]} is not a number",
                    "fix or re-export the file",
                ) from None
        raise
    values = values.reshape(n_frames, n_ch)
    finite = np.isfinite(values)
    if not finite.all():
        k, c = (int(v) for v in np.argwhere(~finite)[0])
        raise file_error(
            path,
            f"frame {k} (line {first_line + int(frame_lines[k])}): {columns[c][0]} {columns[c][1]} is "
            f"{values[k, c]} (NaN or infinite)",
            "repair the capture (fill the gap) and export it again",
        )
    huge = np.abs(values) > MAX_ABS_VALUE
    if huge.any():
        k, c = (int(v) for v in np.argwhere(huge)[0])
        raise file_error(
            path,
            f"frame {k} (line {first_line + int(frame_lines[k])}): {columns[c][0]} {columns[c][1]} is "
            f"{values[k, c]:g}, beyond {MAX_ABS_VALUE:g}",
            "the file is corrupt; re-export it",
        )
    return values


def parse_bvh(path: Path) -> ParsedBvh:
    """Read and parse a BVH file's text (see the module notes for what is refused).

    Raises
    ------
    BadFileError
        Missing, too large or malformed; the message names the file, the line or frame and a fix.
    """
    try:
        n_bytes = path.stat().st_size
        if n_bytes > MAX_FILE_BYTES:
            raise file_error(
                path,
                f"the file is {n_bytes / 2**20:.0f} MiB, over the {MAX_FILE_BYTES // 2**20} MiB a BVH clip may be",
                "cut the take into shorter clips",
            )
        raw = path.read_bytes()
    except OSError as e:
        raise file_error(path, f"cannot read the file ({e.strerror or e})", "check the path") from None
    text = raw.decode("utf-8", errors="replace")
    del raw
    m = re.search(r"^[ \t]*MOTION\b", text, re.MULTILINE)
    head_text = text[: m.start()] if m else text
    nodes = _parse_hierarchy(path, head_text)
    if m is None:
        raise file_error(path, "no MOTION section after the HIERARCHY", "the file is truncated; re-export it")
    motion_line = head_text.count("\n")  # 0-based line index of MOTION
    tail_lines = text[m.start() :].split("\n", 4)  # MOTION, Frames, Frame Time (+ up to one blank line) and the rest
    del text
    n_frames, frame_time, written, data_index = _parse_motion_header(path, tail_lines[:4], motion_line + 1)
    data = "\n".join(tail_lines[data_index:])
    del tail_lines

    columns: list[tuple[str, str]] = []
    names = _unique_names(nodes)
    for node, name in zip(nodes, names, strict=True):  # hierarchy loop
        node.column = len(columns)
        columns.extend((name, ch) for ch in node.channels)
    if not columns:
        raise file_error(path, "the HIERARCHY declares no channels", "a BVH joint needs CHANNELS")
    _check_clip_length(path, n_frames, frame_time, len(nodes))
    values = _parse_motion(path, data, motion_line + data_index + 1, n_frames, columns)
    return ParsedBvh(nodes, names, tuple(columns), n_frames, frame_time, written, values)
