"""``drawover blender-addon --out DIR`` (no bpy needed): the zip Blender installs, and what it must not contain."""

from __future__ import annotations

import re
import tomllib
import zipfile

from drawover.blender.build import ADDON_DIR
from drawover.cli import main


def test_the_zip_holds_the_extension_at_its_root(tmp_path, capsys):
    assert main(["blender-addon", "--out", str(tmp_path / "dist")]) == 0
    (path,) = (tmp_path / "dist").iterdir()
    assert path.name == "drawover-0.1.0.zip" and str(path) in capsys.readouterr().out
    with zipfile.ZipFile(path) as z:
        names = set(z.namelist())
        manifest = tomllib.loads(z.read("blender_manifest.toml").decode())
        sources = {n: z.read(n).decode() for n in names if n.endswith(".py")}
    assert names == {p.name for p in ADDON_DIR.iterdir() if p.suffix in (".py", ".toml")}
    assert "__init__.py" in names
    assert manifest["id"] == "drawover" and manifest["type"] == "add-on" and manifest["schema_version"] == "1.0.0"
    assert tuple(int(x) for x in manifest["blender_version_min"].split(".")) >= (4, 4, 0)  # slotted actions
    # the add-on runs in Blender's Python: it calls the drawover command, it never imports drawover
    for name, text in sources.items():
        assert not re.search(r"^\s*(from|import)\s+drawover\b", text, re.MULTILINE), name


def test_the_same_sources_give_the_same_bytes(tmp_path):
    main(["blender-addon", "--out", str(tmp_path / "a")])
    main(["blender-addon", "--out", str(tmp_path / "b")])
    assert (tmp_path / "a" / "drawover-0.1.0.zip").read_bytes() == (tmp_path / "b" / "drawover-0.1.0.zip").read_bytes()


def test_out_naming_a_file_is_one_line_and_status_2(tmp_path, capsys):
    (tmp_path / "f").write_text("x")
    assert main(["blender-addon", "--out", str(tmp_path / "f")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(tmp_path / "f") in err and "folder" in err
