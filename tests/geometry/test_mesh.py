"""Mesh edges against a plain reference (np.unique on sorted vertex pairs, a loop over faces)."""

from __future__ import annotations

import numpy as np

from drawover.geometry.mesh import edge_faces, unique_edges


def reference(faces: np.ndarray):
    sides = [tuple(sorted((int(f[a]), int(f[b])))) for f in faces for a, b in ((0, 1), (1, 2), (2, 0))]
    edges = sorted(set(sides))
    index = {e: i for i, e in enumerate(edges)}
    users: dict[tuple[int, int], list[int]] = {}
    for k, e in enumerate(sides):
        users.setdefault(e, []).append(k // 3)
    fe = np.array([(users[e] + [-1])[:2] for e in edges])
    return np.array(edges), np.array([index[e] for e in sides]).reshape(-1, 3), fe


def test_edges_match_reference_with_boundaries_and_non_manifold_edges():
    rng = np.random.default_rng(1)
    grid = np.arange(36).reshape(6, 6)  # a 5x5 quad sheet (boundary edges), then repeated faces
    a, b, c, d = grid[:-1, :-1].ravel(), grid[:-1, 1:].ravel(), grid[1:, 1:].ravel(), grid[1:, :-1].ravel()
    sheet = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    for faces in (sheet, np.concatenate([sheet, sheet[:5], sheet[3:9]]), rng.integers(0, 40, (300, 3))):
        e0, fe0, of0 = reference(faces)
        e1, fe1 = unique_edges(faces)
        np.testing.assert_array_equal(e1, e0)
        np.testing.assert_array_equal(fe1, fe0)
        for n in (None, 1000):  # the key base does not change the result
            e2, of2 = edge_faces(faces, n)
            np.testing.assert_array_equal(e2, e0)
            np.testing.assert_array_equal(of2, of0)
