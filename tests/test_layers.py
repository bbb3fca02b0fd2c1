"""The import layers the README names hold (import-linter, contracts in pyproject.toml)."""

from __future__ import annotations

import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
lint = pytest.importorskip("importlinter.cli", reason="import-linter is in the test extras")


def _check(config: Path) -> int:
    sys.path.insert(0, str(ROOT / "src"))
    try:
        return lint.lint_imports(config_filename=str(config), no_cache=True, no_logo=True)
    finally:
        sys.path.remove(str(ROOT / "src"))


def test_the_project_keeps_its_layers():
    assert _check(ROOT / "pyproject.toml") == 0


def test_a_layer_order_the_code_breaks_is_reported(tmp_path):
    # negative control: the same layers upside down must be broken by the real imports (stylize uses rig)
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]
    layers = cfg["contracts"][0]["layers"][::-1]
    text = "\n".join(f'    "{x}",' for x in layers)
    (tmp_path / "c.toml").write_text(
        f'[tool.importlinter]\nroot_package = "drawover"\n\n[[tool.importlinter.contracts]]\nname = "upside down"\n'
        f'type = "layers"\nlayers = [\n{text}\n]\n'
    )
    assert _check(tmp_path / "c.toml") == 1
