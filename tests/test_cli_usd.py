"""``drawover export-usd`` and ``stylize --usd`` from the command line, with and without usd-core."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import pytest

from drawover.cli import main

_BLOCK_PXR = "import sys; sys.modules['pxr'] = None\n"  # any `import pxr` now raises ImportError


def _run(code: str, tmp_path: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", _BLOCK_PXR + code], capture_output=True, text=True, cwd=tmp_path,
                          timeout=300)  # fmt: skip


def test_without_usd_core_the_package_imports_and_export_usd_says_what_to_install(assets, tmp_path: Path) -> None:
    glb = assets / "CesiumMan" / "CesiumMan.glb"
    out = tmp_path / "c.usdc"
    code = (
        "import drawover, drawover.cli, drawover.io.usd_export, drawover.stylize.run\n"
        f"sys.exit(drawover.cli.main(['export-usd', {str(glb)!r}, '--out', {str(out)!r}]))"
    )
    res = _run(code, tmp_path)
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "pip install 'drawover[usd]'" in lines[0]
    assert not out.exists()
    # stylize --usd refuses at once, before any work, rather than after the shot
    res = _run("sys.exit(__import__('drawover.cli').cli.main(['stylize', 'x.json', '--out', 'o', '--usd']))", tmp_path)
    assert res.returncode == 2 and "pip install 'drawover[usd]'" in res.stderr and not (tmp_path / "o").exists()


def test_export_usd_command(assets, tmp_path: Path, capsys) -> None:
    pytest.importorskip("pxr", reason="usd-core is not installed (pip install 'drawover[usd]')")
    from pxr import Usd, UsdSkel

    out = tmp_path / "fox.usdc"
    assert main(["export-usd", str(assets / "Fox" / "Fox.glb"), "--out", str(out), "--clip", "Walk"]) == 0
    assert "'Walk' bound" in capsys.readouterr().out
    stage = Usd.Stage.Open(str(out))
    skel = next(p for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton))
    bound = UsdSkel.BindingAPI(skel).GetAnimationSourceRel().GetTargets()
    assert [p.name for p in bound] == ["Walk"]
    assert sorted(p.GetName() for p in stage.GetPrimAtPath(bound[0].GetParentPath()).GetChildren()) == [
        "Run", "Survey", "Walk"]  # fmt: skip
    # the Fox's texture is written beside the stage and referenced relative to it
    textures = sorted(tmp_path.glob("fox_*.png"))
    assert textures and textures[0].read_bytes().startswith(b"\x89PNG")
    shader = next(p for p in stage.Traverse() if p.GetName() == "BaseColorTexture")
    assert shader.GetAttribute("inputs:file").Get().path == f"./{textures[0].name}"
    assert main(["export-usd", str(assets / "Fox" / "Fox.glb"), "--out", str(out), "--clip", "Nope"]) == 2
    assert "Nope" in capsys.readouterr().err
    assert main(["export-usd", str(assets / "Fox" / "Fox.glb"), "--out", str(tmp_path / "fox.abc")]) == 2
    assert ".usdc" in capsys.readouterr().err


def test_stylize_usd_writes_the_stage_beside_the_glb(tmp_path: Path, capsys) -> None:
    pytest.importorskip("pxr", reason="usd-core is not installed (pip install 'drawover[usd]')")
    from pxr import Usd, UsdSkel

    from drawover.demo.creature import build_creature
    from drawover.demo.dance import dance_animation
    from drawover.demo.run import make_demo_shot
    from drawover.io.gltf_read import load_gltf
    from drawover.io.gltf_write import write_glb

    creature = build_creature()  # the demo's shot, stylized without the demo's renders
    creature = dataclasses.replace(creature, animations=(dance_animation(creature.skeleton),))
    glb = tmp_path / "demo" / "creature.glb"
    write_glb(creature, glb)
    shot = make_demo_shot(load_gltf(glb), glb, tmp_path / "demo", (160, 120))
    out = tmp_path / "out"
    assert main(["stylize", str(shot), "--out", str(out), "--no-render", "--no-progress", "--usd"]) == 0
    assert (out / "stylized.glb").is_file() and (out / "stylized.usdc").is_file()
    stage = Usd.Stage.Open(str(out / "stylized.usdc"))
    skel = next(p for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton))
    assert [p.name for p in UsdSkel.BindingAPI(skel).GetAnimationSourceRel().GetTargets()] == ["stylized"]
    assert any(p.IsA(UsdSkel.BlendShape) for p in stage.Traverse())
    # the folder is still stylize's own: stylizing into it again is accepted, and the stage is rewritten
    before = (out / "stylized.usdc").stat().st_mtime_ns
    assert main(["stylize", str(shot), "--out", str(out), "--no-render", "--no-progress", "--usd"]) == 0
    assert (out / "stylized.usdc").stat().st_mtime_ns != before
