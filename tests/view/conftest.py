"""Test meshes shared by the view tests: a UV sphere, a torus, unwelding, and CesiumMan read with numpy only.

Plain functions handed out by fixtures (the suite imports test modules with ``--import-mode=importlib``,
so a helper module beside the tests would not be importable by name).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

Y_UP = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])  # CesiumMan's file is Z-up


def make_uv_sphere(n_lat: int = 32, n_lon: int = 64, radius: float = 1.0, center=(0.0, 0.0, 0.0)):
    """Vertices ``(V, 3)`` and counter-clockwise faces ``(F, 3)`` of a UV sphere (poles repeated per column)."""
    th, ph = np.meshgrid(
        np.linspace(0, np.pi, n_lat + 1), np.linspace(0, 2 * np.pi, n_lon, endpoint=False), indexing="ij"
    )
    v = np.stack([np.sin(th) * np.cos(ph), np.cos(th), -np.sin(th) * np.sin(ph)], -1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(n_lat), np.arange(n_lon), indexing="ij")
    a, b = i * n_lon + j, i * n_lon + (j + 1) % n_lon
    c, d = (i + 1) * n_lon + (j + 1) % n_lon, (i + 1) * n_lon + j
    f = np.concatenate([np.stack([a, d, c], -1).reshape(-1, 3), np.stack([a, c, b], -1).reshape(-1, 3)])
    return radius * v + np.asarray(center), f


def make_torus(R: float = 1.0, r: float = 0.4, nu: int = 72, nv: int = 36):
    """A torus around +Y: vertices and counter-clockwise faces."""
    u, w = np.meshgrid(
        np.linspace(0, 2 * np.pi, nu, endpoint=False), np.linspace(0, 2 * np.pi, nv, endpoint=False), indexing="ij"
    )
    v = np.stack([(R + r * np.cos(w)) * np.cos(u), r * np.sin(w), (R + r * np.cos(w)) * np.sin(u)], -1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    a, b = i * nv + j, ((i + 1) % nu) * nv + j
    c, d = ((i + 1) % nu) * nv + (j + 1) % nv, i * nv + (j + 1) % nv
    f = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    return v, f


def unweld_mesh(v: np.ndarray, f: np.ndarray):
    """Three vertices of its own for every face (as flat-shaded assets store them)."""
    return v[f.reshape(-1)], np.arange(f.size).reshape(-1, 3)


def load_glb_positions(path) -> tuple[np.ndarray, np.ndarray]:
    """Bind positions and triangles of every primitive, read with pygltflib and numpy only."""
    pygltflib = pytest.importorskip("pygltflib")
    g = pygltflib.GLTF2().load(str(path))
    blob = g.binary_blob()
    dtypes = {5126: np.float32, 5125: np.uint32, 5123: np.uint16, 5121: np.uint8}
    sizes = {"SCALAR": 1, "VEC3": 3}

    def read(i):
        a = g.accessors[i]
        bv = g.bufferViews[a.bufferView]
        dt = np.dtype(dtypes[a.componentType])
        n = sizes[a.type]
        stride = bv.byteStride or dt.itemsize * n
        start = (bv.byteOffset or 0) + (a.byteOffset or 0)
        raw = np.frombuffer(blob, np.uint8, count=stride * (a.count - 1) + dt.itemsize * n, offset=start)
        rows = np.lib.stride_tricks.as_strided(raw, shape=(a.count, dt.itemsize * n), strides=(stride, 1))
        return np.ascontiguousarray(rows).view(dt).reshape(a.count, n)

    verts, tris, off = [], [], 0
    for m in g.meshes:
        for p in m.primitives:
            pos = read(p.attributes.POSITION).astype(np.float64)
            idx = read(p.indices).reshape(-1, 3).astype(np.int64)
            verts.append(pos)
            tris.append(idx + off)
            off += len(pos)
    return np.concatenate(verts), np.concatenate(tris)


@pytest.fixture(scope="session")
def uv_sphere() -> Callable:
    return make_uv_sphere


@pytest.fixture(scope="session")
def torus() -> Callable:
    return make_torus


@pytest.fixture(scope="session")
def unweld() -> Callable:
    return unweld_mesh


@pytest.fixture(scope="session")
def cesium_man(assets: Path) -> tuple[np.ndarray, np.ndarray]:
    """CesiumMan's bind positions (turned Y-up) and triangles."""
    v, f = load_glb_positions(assets / "CesiumMan" / "CesiumMan.glb")
    return v @ Y_UP.T, f
