"""What a shot's outputs are made from, as one digest: how ``drawover batch`` knows they are up to date.

The digest covers the drawover version, the batch's settings that change the outputs (``--no-render``), the
shot file's absolute path and bytes, and the path and bytes of every file the shot names: the character
(and, for a ``.gltf``/``.glb``, the buffers and images its ``uri`` fields name beside it), the motion, the
joint map and each example's drawing. It is stored in the shot's ``report.json`` (``"batch"`` → ``"inputs"``);
a folder whose report holds the same digest, and every output its report lists, is up to date.
"""

from __future__ import annotations

import hashlib
import json
import struct
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import unquote

from drawover.shot import load_shot

INPUTS_FORMAT = "drawover.batch-inputs/1"
_CHUNK = 1 << 20


@dataclass(frozen=True)
class ShotInputs:
    """A shot's input files and their digest.

    Attributes
    ----------
    shot : pathlib.Path
        The shot file, absolute.
    files : tuple of (str, pathlib.Path, str)
        ``(role, absolute path, sha256 hex or "missing")`` in a fixed order, the shot file first.
    digest : str
        ``"sha256:<hex>"`` over :data:`INPUTS_FORMAT`, the drawover version, the settings and ``files``.
    """

    shot: Path
    files: tuple[tuple[str, Path, str], ...]
    digest: str

    def record(self) -> dict:
        """The JSON form stored in ``report.json``."""
        from drawover import __version__

        return {"format": INPUTS_FORMAT, "digest": self.digest, "drawover": __version__,
                "files": [{"role": r, "path": str(p), "sha256": h} for r, p, h in self.files]}  # fmt: skip


def shot_inputs(shot_path: str | Path, settings: dict) -> ShotInputs:
    """Read ``shot_path`` (schema only, no character loaded) and hash it and every file it names.

    Raises
    ------
    BadShotError
        The shot file is missing, not JSON, or breaks the schema (the same message ``drawover stylize`` gives).
        A file it names that is missing hashes as ``"missing"``: the solve then says what is wrong with it.
    """
    from drawover import __version__

    shot = load_shot(shot_path)
    named: list[tuple[str, Path]] = [("shot", shot.path), ("character", shot.character_path)]
    named += [("character file", p) for p in _gltf_files(shot.character_path)]
    if shot.motion_path is not None:
        named.append(("motion", shot.motion_path))
        named += [("motion file", p) for p in _gltf_files(shot.motion_path)]
    if shot.joint_map_path is not None:
        named.append(("joint map", shot.joint_map_path))
    named += [(f"examples[{i}].drawing", ex.drawing) for i, ex in enumerate(shot.examples)]
    files = tuple((role, path, _file_sha256(path)) for role, path in named)
    h = hashlib.sha256(json.dumps([INPUTS_FORMAT, __version__, settings], sort_keys=True).encode())
    for role, path, digest in files:
        h.update(f"\0{role}\0{path}\0{digest}".encode())
    return ShotInputs(shot.path, files, f"sha256:{h.hexdigest()}")


def _file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    try:
        with open(path, "rb") as f:
            while block := f.read(_CHUNK):
                h.update(block)
    except OSError:
        return "missing"
    return h.hexdigest()


def _gltf_files(path: Path) -> list[Path]:
    """The external files (buffers, images) a ``.gltf``/``.glb`` names by relative ``uri``; [] for others."""
    try:
        if path.suffix.lower() == ".gltf":
            doc = json.loads(path.read_bytes())
        elif path.suffix.lower() == ".glb":
            with open(path, "rb") as f:
                head = f.read(20)  # 12-byte header, then the JSON chunk's length and type
                if len(head) < 20 or head[:4] != b"glTF":
                    return []
                doc = json.loads(f.read(struct.unpack_from("<I", head, 12)[0]))
        else:
            return []
    except (OSError, ValueError, RecursionError):
        return []  # the loader says what is wrong with the file
    if not isinstance(doc, dict):
        return []
    found = []
    for key in ("buffers", "images"):
        for item in doc.get(key) or ():
            uri = item.get("uri") if isinstance(item, dict) else None
            if isinstance(uri, str) and uri and not uri.startswith("data:") and "://" not in uri:
                found.append(path.parent / unquote(uri))
    return found


def up_to_date(folder: Path, inputs: ShotInputs) -> bool:
    """Whether ``folder`` holds a complete set of outputs made from ``inputs`` (same digest, every output there)."""
    report = read_report(folder)
    if report is None or _field(_field(report, "batch"), "inputs").get("digest") != inputs.digest:
        return False
    outputs = report.get("outputs") or {}
    names = [outputs.get("glb"), outputs.get("preview"), *(outputs.get("correspondence_images") or ())]
    if not all((folder / n).is_file() for n in names if isinstance(n, str)):
        return False
    n_frames = outputs.get("frames") or 0
    frames = folder / "frames"
    return n_frames == 0 or (frames.is_dir() and sum(1 for _ in frames.glob("*.png")) == n_frames)


def read_report(folder: Path) -> dict | None:
    """``folder/report.json`` of ``drawover.report/1``, or None (missing, unreadable, another format)."""
    try:
        data = json.loads((folder / "report.json").read_bytes())
    except (OSError, ValueError, RecursionError):
        return None
    return data if isinstance(data, dict) and data.get("format") == "drawover.report/1" else None


def _field(d: dict, key: str) -> dict:
    v = d.get(key)
    return v if isinstance(v, dict) else {}


def report_shot(report: dict) -> Path | None:
    """The shot file a report was made from, absolute: the batch's record, else the report's ``"shot"``."""
    shot = _field(report, "batch").get("shot", report.get("shot"))
    return Path(shot).resolve() if isinstance(shot, str) and shot else None
