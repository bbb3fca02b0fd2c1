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


def unique_edges(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Undirected edges of a triangle mesh and the edge of each face side.

    Returns
    -------
    edges : (E, 2) int64
        Sorted vertex pairs ``(a < b)``.
    face_edge : (F, 3) int64
        Edge index of each face's sides ``(v0 v1), (v1 v2), (v2 v0)``.
    """
    f = np.asarray(faces, dtype=np.int64)
    sides = np.stack([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]], axis=1).reshape(-1, 2)
    sides = np.sort(sides, axis=1)
    edges, inverse = np.unique(sides, axis=0, return_inverse=True)
    return edges, inverse.reshape(-1, 3)


def edge_faces(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Edges with the (up to two) faces on each side.

    Returns
    -------
    edges : (E, 2) int64
    faces_of_edge : (E, 2) int64
        The first two faces using each edge; ``-1`` where an edge has only one (a boundary).
        Non-manifold edges (three or more faces) keep their first two.
    """
    edges, face_edge = unique_edges(faces)
    flat = face_edge.ravel()
    face_ids = np.repeat(np.arange(len(faces)), 3)
    order = np.argsort(flat, kind="stable")
    e_sorted, f_sorted = flat[order], face_ids[order]
    start = np.searchsorted(e_sorted, np.arange(len(edges)))
    count = np.bincount(flat, minlength=len(edges))
    out = np.full((len(edges), 2), -1, dtype=np.int64)
    out[:, 0] = f_sorted[start]
    has2 = count >= 2
    out[has2, 1] = f_sorted[start[has2] + 1]
    return edges, out
