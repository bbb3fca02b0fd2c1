"""Triangle-mesh helpers: normals, welding by position, edges and their faces."""

from __future__ import annotations

import numpy as np


def face_normals(vertices: np.ndarray, faces: np.ndarray, unit: bool = True) -> np.ndarray:
    """Normals of triangles (counter-clockwise = front).

    ``vertices (..., V, 3), faces (F, 3) -> (..., F, 3)``; with ``unit=False`` their length is twice
    the triangle area.
    """
    v = np.asarray(vertices, dtype=np.float64)
    a, b, c = v[..., faces[:, 0], :], v[..., faces[:, 1], :], v[..., faces[:, 2], :]
    n = np.cross(b - a, c - a)
    if unit:
        n = n / np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-30)
    return n


def vertex_normals(vertices: np.ndarray, faces: np.ndarray, weld: np.ndarray | None = None) -> np.ndarray:
    """Area-weighted vertex normals. ``(..., V, 3), (F, 3) -> (..., V, 3)`` unit vectors.

    ``weld`` (from :func:`weld_by_position`) makes vertices that share a position share a normal, so an
    unwelded (flat-shaded) mesh gets smooth normals.
    """
    v = np.asarray(vertices, dtype=np.float64)
    n_v = v.shape[-2]
    fn = face_normals(v, faces, unit=False)
    key = np.arange(n_v) if weld is None else weld
    n_keys = int(key.max(initial=-1)) + 1
    flat = v.reshape(-1, n_v, 3)
    fnf = fn.reshape(flat.shape[0], -1, 3)
    out = np.empty_like(flat)
    idx = key[faces].ravel()
    for b in range(flat.shape[0]):  # batch of poses; each is one bincount per component
        acc = np.stack(
            [np.bincount(idx, np.repeat(fnf[b, :, c], 3), minlength=n_keys) for c in range(3)],
            axis=-1,
        )
        out[b] = acc[key]
    out /= np.maximum(np.linalg.norm(out, axis=-1, keepdims=True), 1e-30)
    return out.reshape(v.shape)


def weld_by_position(vertices: np.ndarray, tolerance: float = 1e-6) -> np.ndarray:
    """Map each vertex to one representative index among vertices at the same position.

    Parameters
    ----------
    vertices : (V, 3) float
    tolerance : float
        Relative to the bounding-box diagonal; positions closer than that (after snapping to a grid
        of that size) are merged.

    Returns
    -------
    (V,) int64
        Welded id in ``0..U-1`` of each vertex, ids ordered by first appearance.
    """
    v = np.asarray(vertices, dtype=np.float64)
    if len(v) == 0:
        return np.zeros(0, dtype=np.int64)
    diag = float(np.linalg.norm(v.max(0) - v.min(0))) or 1.0
    q = np.round((v - v.min(0)) / (tolerance * diag)).astype(np.int64)
    _, first, inverse = np.unique(q, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.ravel()
    # renumber by first appearance so ids are stable and in vertex order
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return rank[inverse]


def _side_keys(faces: np.ndarray, n_vertices: int | None) -> tuple[np.ndarray, np.ndarray, int]:
    """Face sides ``(3F, 2)`` sorted within each row and a 1-D integer key per side; ``n`` is the key base."""
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    sides = np.stack([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]], axis=1).reshape(-1, 2)
    sides = np.sort(sides, axis=1)
    n = int(f.max(initial=-1)) + 1 if n_vertices is None else max(int(n_vertices), int(f.max(initial=-1)) + 1)
    return sides, sides[:, 0] * np.int64(max(n, 1)) + sides[:, 1], max(n, 1)


def edge_keys(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """Sorted keys ``a * n_vertices + b`` (``a < b``) of a mesh's undirected edges, for membership look-ups.

    An edge ``(a, b)`` is in the mesh when ``a * n + b`` (with ``a < b``) is found by ``np.searchsorted``.
    """
    return np.unique(_side_keys(faces, n_vertices)[1])


def unique_edges(faces: np.ndarray, n_vertices: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Undirected edges of a triangle mesh and the edge of each face side.

    ``n_vertices`` (default: the largest index + 1) is only the base of the 1-D edge keys, sorted with
    one ``argsort`` (an order of magnitude faster than ``np.unique(axis=0)`` on pairs).

    Returns
    -------
    edges : (E, 2) int64
        Sorted vertex pairs ``(a < b)``, in lexicographic order.
    face_edge : (F, 3) int64
        Edge index of each face's sides ``(v0 v1), (v1 v2), (v2 v0)``.
    """
    sides, key, n = _side_keys(faces, n_vertices)
    if n >= 2**31:  # keys would overflow int64: pairs the slow way
        edges, inverse = np.unique(sides, axis=0, return_inverse=True)
        return edges, inverse.reshape(-1, 3)
    uniq, inverse = np.unique(key, return_inverse=True)
    return np.stack([uniq // n, uniq % n], axis=1), inverse.reshape(-1, 3)


def edge_faces(faces: np.ndarray, n_vertices: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Edges with the (up to two) faces on each side.

    ``n_vertices`` as for :func:`unique_edges`.

    Returns
    -------
    edges : (E, 2) int64
        As :func:`unique_edges`.
    faces_of_edge : (E, 2) int64
        The first two faces using each edge; ``-1`` where an edge has only one (a boundary).
        Non-manifold edges (three or more faces) keep their first two.
    """
    edges, face_edge = unique_edges(faces, n_vertices)
    flat = face_edge.ravel()
    order = np.argsort(flat, kind="stable")
    start = np.searchsorted(flat[order], np.arange(len(edges)))
    count = np.bincount(flat, minlength=len(edges))
    face_of_side = order // 3
    out = np.full((len(edges), 2), -1, dtype=np.int64)
    out[:, 0] = face_of_side[start]
    has2 = count >= 2
    out[has2, 1] = face_of_side[start[has2] + 1]
    return edges, out
