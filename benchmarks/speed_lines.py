"""Line extraction on ~100,000 faces vs the face-pair test built on trimesh's ``face_adjacency``.

Mesh (seeded): a UV sphere, 224 x 224 quads = 100,352 triangles (shared vertices), with a bumpy radius
(low-frequency sines) so its silhouette has folds and inner contours. Camera 1024 x 768.

Two rows, each side by side:

* topology (once per mesh): ours :func:`drawover.view.lines.line_topology` (edges and their two faces;
  weld given, as the pipeline computes it once from the bind pose) vs ``trimesh.Trimesh(v, f,
  process=False).face_adjacency`` + ``face_adjacency_edges`` on a fresh object (trimesh caches them).
* per frame: ours :func:`~drawover.view.lines.extract_lines` (silhouettes only: front/back face test on
  every edge, near-plane clipping, projection, **visibility** sampled against the z-buffer every half
  pixel) vs the same face-pair classification with trimesh's adjacency and face normals (no visibility: it
  has none). The z-buffer (our rasteriser) is made once, outside the timing. Ours does strictly more work.

Checked: every visible silhouette edge we return is a silhouette edge of trimesh's face-pair test.
"""

from __future__ import annotations

import numpy as np

from benchmarks._util import Row, failure, have, side_by_side, timed_row
from drawover.view.camera import look_at_camera
from drawover.view.lines import SILHOUETTE, extract_lines, line_topology
from drawover.view.raster import rasterize

SECTION = "4. line extraction"


def bumpy_sphere(n: int) -> tuple[np.ndarray, np.ndarray]:
    """UV sphere with ``n`` x ``n`` quads (poles: degenerate quads collapse to fans); ``2 n^2`` faces."""
    th = np.linspace(0, np.pi, n + 1)
    ph = np.linspace(0, 2 * np.pi, n + 1)[:-1]
    T, P = np.meshgrid(th, ph, indexing="ij")
    r = 1.0 + 0.08 * np.sin(5 * P) * np.sin(3 * T) + 0.05 * np.sin(11 * T + 2 * P)
    v = np.stack([r * np.sin(T) * np.cos(P), r * np.cos(T), r * np.sin(T) * np.sin(P)], -1).reshape(-1, 3)
    # merge the pole rings to single vertices so the mesh is closed
    i = np.arange(n + 1)[:, None] * n + np.arange(n)[None]
    i[0] = 0
    i[-1] = n * n
    a, b = i[:-1], i[1:]
    a1, b1 = np.roll(a, -1, axis=1), np.roll(b, -1, axis=1)
    f = np.concatenate([np.stack([a, b, b1], -1).reshape(-1, 3), np.stack([a, b1, a1], -1).reshape(-1, 3)])
    return v, f


def face_pair_trimesh(tm, eye: np.ndarray) -> np.ndarray:
    """Silhouette edges ``(S, 2)`` (sorted vertex ids) by the front/back test over trimesh's face pairs."""
    fa = tm.face_adjacency
    front = np.einsum("ij,ij->i", tm.face_normals, eye - tm.vertices[tm.faces[:, 0]]) > 0
    sil = front[fa[:, 0]] != front[fa[:, 1]]
    return np.sort(tm.face_adjacency_edges[sil], axis=1)


def run(quick: bool) -> list[Row]:
    n, size, repeats = (60, (320, 240), 3) if quick else (224, (1024, 768), 15)
    v, f = bumpy_sphere(n)
    eye = np.array([0.4, 0.9, 2.8])
    cam = look_at_camera(eye, [0.0, 0.0, 0.0], yfov_deg=45.0, width=size[0], height=size[1])
    rb = rasterize(cam, v, f)
    weld = np.arange(len(v))
    topo = line_topology(v, f, weld)
    label = f"{len(f):,} faces"
    ours_topo = lambda: line_topology(v, f, weld)  # noqa: E731
    ours_lines = lambda: extract_lines(cam, v, f, rb, topo, kinds=(SILHOUETTE,))  # noqa: E731
    if not have("trimesh"):
        rows = []
        for name, fn in ((f"topology ({label})", ours_topo), (f"silhouettes per frame ({label})", ours_lines)):
            a, _, _ = side_by_side(fn, None, repeats)
            rows.append(
                timed_row(SECTION, name, a, peer_name="trimesh face_adjacency", status="not installed: trimesh")
            )
        return rows
    try:
        import trimesh

        def peer_topo():
            tm = trimesh.Trimesh(v, f, process=False)
            return tm.face_adjacency, tm.face_adjacency_edges

        tm = trimesh.Trimesh(v, f, process=False)
        face_pair_trimesh(tm, eye)  # fill its caches (adjacency, normals)
        peer_lines = lambda: face_pair_trimesh(tm, eye)  # noqa: E731
        ls = ours_lines()
        sil = {tuple(e) for e in face_pair_trimesh(tm, eye)}
        ours_edges = {tuple(e) for e in np.sort(ls.edge, axis=1)}
        subset = len(ours_edges - sil)
        a, b, r = side_by_side(ours_topo, peer_topo, repeats)
        row1 = timed_row(
            SECTION,
            f"topology, once per mesh ({label})",
            a,
            b,
            r,
            peer_name=f"trimesh {trimesh.__version__} face_adjacency (fresh Trimesh)",
        )
        a, b, r = side_by_side(ours_lines, peer_lines, repeats)
        row2 = timed_row(
            SECTION,
            f"silhouettes per frame ({label}, {size[0]}x{size[1]})",
            a,
            b,
            r,
            peer_name="face-pair test on trimesh adjacency (no visibility)",
            notes=(
                f"ours includes visibility: {len(ours_edges):,} visible of {len(sil):,} silhouette "
                f"edges; {subset} of ours not in trimesh's set"
            ),
            extra={"visible_edges": len(ours_edges), "silhouette_edges": len(sil), "not_in_peer": subset},
        )
        return [row1, row2]
    except Exception as exc:  # noqa: BLE001
        a, _, _ = side_by_side(ours_lines, None, repeats)
        return [
            timed_row(
                SECTION, f"silhouettes per frame ({label})", a, peer_name="trimesh", status=f"failed: {failure(exc)}"
            )
        ]
