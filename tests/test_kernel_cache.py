"""The kernels' on-disk cache works for an install nobody may write to: numba falls back to the user's cache.

drawover installed into a read-only site folder (a system package, a shared studio install) cannot keep numba's
cache in ``__pycache__`` beside its modules; numba then writes it under the user's cache folder
(``$XDG_CACHE_HOME/numba``, by default ``~/.cache/numba``), so the second run loads the kernels instead of
compiling them again. Checked on a real copy of the package in a folder the running user cannot write (as root,
the child drops to user ``nobody``, for whom the folder is read-only), against a writable copy as the control.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "drawover"

# Calls one small kernel and prints which kernels compiled and where the cache lives.
CHILD = r"""
import json, sys
from numba.core import event
compiled = []
class L(event.Listener):
    def on_start(self, ev): compiled.append(ev.data["dispatcher"].py_func.__qualname__)
    def on_end(self, ev): pass
event.register("numba:compile", L())
import numpy as np
import drawover
from drawover.geometry.graph import incidence_csr
off, inc = incidence_csr(3, np.array([0, 1]), np.array([1, 2]))
assert off.tolist() == [0, 1, 3, 4] and sorted(inc[1:3].tolist()) == [0, 1]
print(json.dumps({"file": drawover.__file__, "compiled": compiled,
                  "cache": str(incidence_csr._cache._cache_path)}))
"""


def _run(site: Path, xdg: Path, as_nobody: bool) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "PYTHONPATH")}
    env.update(PYTHONPATH=str(site), XDG_CACHE_HOME=str(xdg), HOME=str(xdg))
    cmd = [sys.executable, "-c", CHILD]
    if as_nobody:
        cmd = ["setpriv", "--reuid=65534", "--regid=65534", "--clear-groups", *cmd]
    p = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=xdg, timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads(p.stdout.strip().splitlines()[-1])


def _site(tmp_path: Path, name: str) -> Path:
    site = tmp_path / name
    shutil.copytree(SRC, site / "drawover", ignore=shutil.ignore_patterns("__pycache__"))
    return site


@pytest.fixture
def tmp() -> Path:
    """A folder ``nobody`` can reach (pytest's own is private to the user running it)."""
    import tempfile

    d = Path(tempfile.mkdtemp(prefix="drawover_cache_test_"))
    d.chmod(0o755)
    yield d
    for p in [d, *d.rglob("*")]:
        if not p.is_symlink():
            p.chmod(0o755 if p.is_dir() else 0o644)
    shutil.rmtree(d)


@pytest.fixture
def nobody() -> bool:
    """Whether the child must drop to ``nobody`` for the permission bits to count (root ignores them)."""
    if os.geteuid() != 0:
        return False
    if shutil.which("setpriv") is None:
        pytest.skip("running as root without setpriv: a read-only folder cannot be simulated")
    probe = subprocess.run(["setpriv", "--reuid=65534", "--regid=65534", "--clear-groups", sys.executable, "-c",
                            "import numba"], capture_output=True, text=True, cwd="/", timeout=120)  # fmt: skip
    if probe.returncode != 0:  # e.g. the venv lies in a folder only its owner may enter (mktemp -d makes 0700)
        pytest.skip(f"user nobody cannot import numba from {sys.executable}: its folder is private to root, so a "
                    "read-only install cannot be simulated here")  # fmt: skip
    return True


def test_read_only_install_caches_in_the_user_cache_and_does_not_recompile(tmp, nobody):
    site = _site(tmp, "ro_site")
    xdg = tmp / "home_cache"
    xdg.mkdir()
    if nobody:
        os.chown(xdg, 65534, 65534)
    for p in [site, *site.rglob("*")]:
        p.chmod(0o555 if p.is_dir() else 0o444)
    first = _run(site, xdg, nobody)
    second = _run(site, xdg, nobody)
    assert first["file"].startswith(str(site))
    assert "incidence_csr" in first["compiled"]  # an empty cache: compiled once ...
    assert Path(first["cache"]).is_relative_to(xdg / "numba"), first["cache"]
    assert list(Path(first["cache"]).glob("graph.incidence_csr-*.nbi"))
    assert second["compiled"] == [], second  # ... and loaded from the user cache on the next run
    assert not list(site.rglob("*.nbi"))


def test_writable_install_caches_beside_the_modules(tmp, nobody):
    """The control: where the package folder is writable, the cache stays in its ``__pycache__``."""
    site = _site(tmp, "rw_site")
    xdg = tmp / "home_cache"
    xdg.mkdir()
    if nobody:
        for p in [site, *site.rglob("*"), xdg]:
            os.chown(p, 65534, 65534)
    first = _run(site, xdg, nobody)
    second = _run(site, xdg, nobody)
    assert Path(first["cache"]) == site / "drawover" / "geometry" / "__pycache__"
    assert "incidence_csr" in first["compiled"] and second["compiled"] == []
    assert not (xdg / "numba").exists()
