"""Open any supported character file by its extension."""

from __future__ import annotations

from pathlib import Path

from drawover.errors import file_error
from drawover.rig.character import Character

SUPPORTED = (".glb", ".gltf", ".bvh")


def load_character(path: str | Path) -> Character:
    """Read a ``.glb`` / ``.gltf`` character or a ``.bvh`` clip (given a generated body).

    Raises
    ------
    BadFileError
        For a missing file, an unsupported extension or any problem inside the file.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if not path.exists():
        raise file_error(path, "file not found", "check the path")
    if path.is_dir():
        raise file_error(path, "is a folder, not a character file", f"give a {'/'.join(SUPPORTED)} file")
    if not path.is_file():  # a FIFO or a device: reading it would block or never end
        raise file_error(path, "is not a regular file (a pipe or a device)", f"give a {'/'.join(SUPPORTED)} file")
    if suffix in (".glb", ".gltf"):
        from drawover.io.gltf_read import load_gltf

        return load_gltf(path)
    if suffix == ".bvh":
        from drawover.io.bvh import load_bvh

        return load_bvh(path)
    raise file_error(path, f"unsupported file type {suffix or '(none)'}", f"give a {', '.join(SUPPORTED)} file")
