"""Build the Blender extension zip from the add-on's sources in this package."""

from __future__ import annotations

import io
import re
import zipfile
from pathlib import Path

from drawover.errors import file_error
from drawover.io.files import atomic_write_bytes

#: The add-on's sources, beside this module.
ADDON_DIR = Path(__file__).with_name("addon")
MANIFEST = "blender_manifest.toml"


def addon_files() -> list[Path]:
    """The files that make the extension: its manifest and Python modules, sorted."""
    return sorted([ADDON_DIR / MANIFEST, *ADDON_DIR.glob("*.py")])


def manifest_field(name: str) -> str:
    """A string field of the manifest (``id``, ``version``) read with a plain pattern (no TOML reader needed)."""
    text = (ADDON_DIR / MANIFEST).read_text(encoding="utf-8")
    m = re.search(rf'^{name}\s*=\s*"([^"]*)"', text, re.MULTILINE)
    if m is None:
        raise ValueError(f"{MANIFEST} has no {name} field")
    return m.group(1)


def zip_name() -> str:
    """``drawover-<version>.zip``, the name Blender's own ``extension build`` gives it."""
    return f"{manifest_field('id')}-{manifest_field('version')}.zip"


def build_zip(out_dir: str | Path) -> Path:
    """Write the extension zip into ``out_dir`` (made if missing) and return its path.

    The manifest and modules sit at the zip's root, as Blender's *Install from Disk* expects. The same sources
    give the same bytes (fixed timestamps), so a rebuilt zip only changes when the add-on does.

    Raises
    ------
    BadFileError
        When ``out_dir`` exists and is not a folder.
    """
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise file_error(out_dir, "is a file, not a folder", "give --out a folder for the zip")
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        for path in addon_files():
            info = zipfile.ZipInfo(path.name, date_time=(2024, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            z.writestr(info, path.read_bytes())
    out_dir.mkdir(parents=True, exist_ok=True)
    target = out_dir / zip_name()
    atomic_write_bytes(target, buf.getvalue())
    return target
