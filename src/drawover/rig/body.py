"""A generated skinned body around a skeleton: smooth capsules and blobs, meshed by marching cubes.

BVH files carry motion but no mesh, and the demo creature has no input files at all; both get their
skin here. The body is the zero level set of a signed distance field (negative inside):

* one capsule around every bone segment (a joint's position to each child's position), optionally
  tapered (a radius at each end);
* optional ellipsoid *blobs* attached to a joint (a belly, a head, eyes, hands);

blended with the polynomial smooth minimum (Quilez), so that bones melt into each other like clay, and
meshed with :func:`skimage.measure.marching_cubes` on a grid fitted to the skeleton. Skin weights fall
off smoothly with the distance from each joint's primitives (at most four influences, rows summing to
1); the bones are the joint nodes and each inverse bind matrix is the inverse of the joint's rest world
transform, so the rest pose skins to the bind mesh exactly.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from skimage.measure import marching_cubes

from drawover.geometry.mesh import vertex_normals
from drawover.geometry.transforms import invert_affine
from drawover.rig.character import Part, SkinnedMesh
from drawover.rig.skeleton import Skeleton

DEFAULT_COLOR = (0.78, 0.80, 0.84, 1.0)
#: Most skeleton nodes a body is generated for: the primitive-connection tables grow as the cube of the
#: node count and the field's cost as nodes x grid points (256 sibling bones: about 15 s and 1.5 GB).
MAX_BODY_NODES = 256
_CARVE_FLOATS = 2**22  # (points, primitives) distances per carve chunk: ~100 MB of float64 temporaries


@dataclass(frozen=True)
class Blob:
    """An axis-aligned ellipsoid attached to a joint (in the world rest frame).

    Attributes
    ----------
    node : int
        Skeleton node it moves with; must be a joint.
    center : (3,) float
        Centre in world rest coordinates (metres).
    radii : (3,) float
        Semi-axes along world x, y, z (metres).
    color : (4,) float or None
        RGBA in [0, 1] of the vertices that lie on this blob; None keeps the body colour.
    blend : float or None
        Smooth-union width with what came before (metres); None uses the body's blend width and 0
        makes a sharp union (eyes, pupils).
    """

    node: int
    center: tuple[float, float, float]
    radii: tuple[float, float, float]
    color: tuple[float, float, float, float] | None = None
    blend: float | None = None


@dataclass(frozen=True)
class Paint:
    """A colour-only ellipsoid region: vertices inside it take ``color`` (it adds no geometry).

    ``softness`` (metres) is the width of the fade at the region's border.
    """

    center: tuple[float, float, float]
    radii: tuple[float, float, float]
    color: tuple[float, float, float, float]
    softness: float = 0.01


@dataclass(frozen=True)
class _Primitives:
    """Flattened primitives: capsules first, then blobs."""

    a: np.ndarray  # (S, 3) capsule start
    b: np.ndarray  # (S, 3) capsule end
    ra: np.ndarray  # (S,) radius at a
    rb: np.ndarray  # (S,) radius at b
    seg_owner: np.ndarray  # (S,) node index
    seg_end: np.ndarray  # (S,) node at b (the owner for stubs and mittens)
    blob_center: np.ndarray  # (Bl, 3)
    blob_radii: np.ndarray  # (Bl, 3)
    blob_owner: np.ndarray  # (Bl,)
    blob_blend: np.ndarray  # (Bl,)
    blob_color: list  # length Bl, (4,) or None

    @property
    def n_seg(self) -> int:
        return len(self.a)

    @property
    def owners(self) -> np.ndarray:
        return np.concatenate([self.seg_owner, self.blob_owner])

    @property
    def size(self) -> np.ndarray:
        """A characteristic radius of each primitive. ``(S + Bl,)``."""
        return np.concatenate([np.maximum(self.ra, self.rb), self.blob_radii.min(axis=1)])


def capsule_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray, ra: float, rb: float) -> np.ndarray:
    """Signed distance (approximate for tapered capsules) from points to one capsule.

    Parameters
    ----------
    points : (..., 3) float
        Query points, metres.
    a, b : (3,) float
        Segment ends.
    ra, rb : float
        Radius at ``a`` and at ``b`` (linear in between).

    Returns
    -------
    (...,) float64, negative inside.
    """
    p = np.asarray(points, dtype=np.float64) - a
    ba = np.asarray(b, dtype=np.float64) - a
    den = float(ba @ ba)
    t = np.clip((p @ ba) / den, 0.0, 1.0) if den > 0 else np.zeros(p.shape[:-1])
    d = np.linalg.norm(p - t[..., None] * ba, axis=-1)
    return d - (ra + (rb - ra) * t)


def ellipsoid_distance(points: np.ndarray, center: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Approximate signed distance to an axis-aligned ellipsoid (Quilez's bound, exact for spheres).

    ``points (..., 3) -> (...,)`` float64, negative inside.
    """
    q = (np.asarray(points, dtype=np.float64) - center) / radii
    k0 = np.linalg.norm(q, axis=-1)
    k1 = np.linalg.norm(q / radii, axis=-1)
    return np.where(k1 > 1e-12, k0 * (k0 - 1.0) / np.maximum(k1, 1e-12), -np.min(radii))


def smooth_min(a: np.ndarray, b: np.ndarray, k: float) -> np.ndarray:
    """Polynomial smooth minimum of two distance fields; exactly ``min(a, b)`` where ``|a - b| >= k``."""
    if k <= 0:
        return np.minimum(a, b)
    h = np.clip(0.5 + 0.5 * (b - a) / k, 0.0, 1.0)
    return b + (a - b) * h - k * h * (1.0 - h)


def _auto_radius(skeleton: Skeleton, P: np.ndarray, seg: np.ndarray, height: float) -> np.ndarray:
    """Per-node capsule radius: proportional to the bone length, clamped to the skeleton's height.

    Trunk joints (on the path from the root to the head, the shallowest node named like one, or else
    to the highest leaf) are thickened: torso below the
    highest branching joint (the one the arms hang from), neck above it, head on the last segment.
    """
    n = skeleton.n_nodes
    length = np.zeros(n)
    if len(seg):
        seg_len = np.linalg.norm(P[seg[:, 1]] - P[seg[:, 0]], axis=1)
        np.maximum.at(length, seg[:, 0], seg_len)
    r = np.clip(0.2 * length, 0.02 * height, 0.05 * height)
    path = _trunk_path(skeleton, P)
    if not path:
        return r
    on_path = np.zeros(n, dtype=bool)
    on_path[path] = True
    off_children = np.bincount(skeleton.parents[(skeleton.parents >= 0) & ~on_path], minlength=n)
    branching = [i for i, j in enumerate(path) if off_children[j] >= 2]
    b = branching[-1] if branching else len(path) - 1
    for i, j in enumerate(path[:-1]):  # a path of a dozen nodes, not vertices
        if i < b:
            r[j] = max(r[j], 0.075 * height)
        elif i == len(path) - 2:
            r[j] = max(r[j], 0.06 * height)
        else:
            r[j] = min(max(r[j], 0.03 * height), 0.035 * height)
    return r


def _trunk_path(skeleton: Skeleton, P: np.ndarray) -> list[int]:
    """Nodes from the root to the head's leaf (the shallowest node named like a head, or the highest leaf)."""
    n = skeleton.n_nodes
    children = np.bincount(skeleton.parents[skeleton.parents >= 0], minlength=n)
    leaves = np.flatnonzero(children == 0)
    if len(leaves) == 0:
        return []
    heads = [i for i, name in enumerate(skeleton.names) if "head" in name.lower()]
    if heads:  # follow the shallowest node named like a head to a leaf below it
        top = min(heads, key=lambda i: (len(_ancestors(skeleton, i)), i))
        while children[top]:
            top = int(np.flatnonzero(skeleton.parents == top)[0])
    else:  # the highest leaf of the rest pose
        top = int(leaves[np.argmax(P[leaves, 1])])
    path = [top]
    while skeleton.parents[path[-1]] >= 0:
        path.append(int(skeleton.parents[path[-1]]))
    return path[::-1]  # root ... top leaf


def _ancestors(skeleton: Skeleton, i: int) -> list[int]:
    out = []
    while skeleton.parents[i] >= 0:
        i = int(skeleton.parents[i])
        out.append(i)
    return out


def _segments(skeleton: Skeleton, P: np.ndarray, height: float) -> np.ndarray:
    """Automatic bone segments ``(S, 2)`` (owner joint, end node): a joint to each child, non-zero length."""
    parents = skeleton.parents
    child = np.flatnonzero(parents >= 0)
    pairs = np.stack([parents[child], child], axis=1)
    pairs = pairs[skeleton.is_joint[pairs[:, 0]]]
    length = np.linalg.norm(P[pairs[:, 1]] - P[pairs[:, 0]], axis=1)
    return pairs[length > 1e-4 * height]


def _descendants(skeleton: Skeleton, j: int) -> np.ndarray:
    """``j`` and every node below it. ``(k,) int64``."""
    inside = np.zeros(skeleton.n_nodes, dtype=bool)
    inside[j] = True
    for i in range(j + 1, skeleton.n_nodes):  # parents[i] < i: one pass in order
        if skeleton.parents[i] >= 0 and inside[skeleton.parents[i]]:
            inside[i] = True
    return np.flatnonzero(inside)


def _mittens(skeleton: Skeleton, P: np.ndarray, height: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Hands with tiny finger and thumb bones, as one capsule each: ``(start (M, 3), end (M, 3), owner (M,))``.

    A *hand* is the shallowest joint off the trunk whose subtree ends in two or more leaves, all within
    12 % of the skeleton's height of it (CMU's wrist with its lhand, fingers and thumb, a full set of
    finger chains). Its capsule runs from the joint to the mean of those leaves and moves with the joint
    alone: finger bones a centimetre long rotate with the mocap's noise and would tear a marching-cubes
    surface (a few cells across) into slivers.
    """
    n = skeleton.n_nodes
    parents = skeleton.parents
    children = np.bincount(parents[parents >= 0], minlength=n)
    on_trunk = np.zeros(n, dtype=bool)
    on_trunk[_trunk_path(skeleton, P)] = True
    done = np.zeros(n, dtype=bool)
    a, b, owner = [], [], []
    for j in range(n):  # nodes (tens), in parent-first order
        if done[j] or on_trunk[j] or not skeleton.is_joint[j] or parents[j] < 0 or children[j] == 0:
            continue
        sub = _descendants(skeleton, j)
        leaves = sub[children[sub] == 0]
        if len(leaves) < 2 or np.max(np.linalg.norm(P[sub] - P[j], axis=1)) > 0.12 * height:
            continue
        end = P[leaves].mean(axis=0)
        if np.linalg.norm(end - P[j]) <= 1e-4 * height:
            continue
        done[sub] = True
        a.append(P[j])
        b.append(end)
        owner.append(j)
    return np.array(a).reshape(-1, 3), np.array(b).reshape(-1, 3), np.array(owner, dtype=np.int64)


def _gather(
    skeleton: Skeleton,
    P: np.ndarray,
    radius: np.ndarray | None,
    segments: np.ndarray | None,
    blobs: Sequence[Blob],
) -> tuple[_Primitives, float]:
    n = skeleton.n_nodes
    lo, hi = P.min(axis=0), P.max(axis=0)
    height = float(max(np.max(hi - lo), 1e-3))  # the extent, whatever way the rest pose faces
    if segments is None:
        seg = _segments(skeleton, P, height)
        # stubs for leaf joints (no children at all): continue the parent bone's direction
        children = np.bincount(skeleton.parents[skeleton.parents >= 0], minlength=n)
        leaf = np.flatnonzero((children == 0) & skeleton.is_joint & (skeleton.parents >= 0))
        d = P[leaf] - P[skeleton.parents[leaf]]
        keep = np.linalg.norm(d, axis=1) > 1e-4 * height
        stub_a, stub_end, stub_owner = P[leaf[keep]], P[leaf[keep]] + 0.4 * d[keep], leaf[keep]
        mitten_a, mitten_b, mitten_owner = _mittens(skeleton, P, height)
        if len(mitten_owner):  # the hand's own bones, the fingers' and their stubs become one mitten
            merged = np.zeros(n, dtype=bool)
            for j in mitten_owner:
                merged[_descendants(skeleton, int(j))] = True
            seg = seg[~merged[seg[:, 0]]]
            keep_stub = ~merged[stub_owner]
            stub_a = np.concatenate([stub_a[keep_stub], mitten_a])
            stub_end = np.concatenate([stub_end[keep_stub], mitten_b])
            stub_owner = np.concatenate([stub_owner[keep_stub], mitten_owner])
    else:
        seg = np.asarray(segments, dtype=np.int64).reshape(-1, 2)
        stub_a = stub_end = np.zeros((0, 3))
        stub_owner = np.zeros(0, dtype=np.int64)
    if np.any(~skeleton.is_joint[seg[:, 0]]) or np.any(~skeleton.is_joint[stub_owner]):
        raise ValueError("build_body: every segment must start at a joint node (is_joint)")
    if radius is None:
        r = _auto_radius(skeleton, P, seg, height)
        if segments is None and len(mitten_owner):  # a third of its length thick, within the limb range
            m_len = np.linalg.norm(mitten_b - mitten_a, axis=1)
            r[mitten_owner] = np.clip(0.3 * m_len, 0.02 * height, 0.035 * height)
        r2 = np.stack([r, r], axis=1)
    else:
        r2 = np.asarray(radius, dtype=np.float64)
        if r2.shape == (n,):
            r2 = np.stack([r2, r2], axis=1)
        if r2.shape != (n, 2) or np.any(r2 <= 0):
            raise ValueError(f"build_body: radius must be positive, shape ({n},) or ({n}, 2), got {r2.shape}")
    is_mitten = np.zeros(len(stub_owner), dtype=bool)
    if segments is None:
        is_mitten[len(stub_owner) - len(mitten_owner) :] = True
    a = np.concatenate([P[seg[:, 0]], stub_a])
    b = np.concatenate([P[seg[:, 1]], stub_end])
    owner = np.concatenate([seg[:, 0], stub_owner]).astype(np.int64)
    ra = np.concatenate([r2[seg[:, 0], 0], r2[stub_owner, 1]])
    rb = np.concatenate([r2[seg[:, 0], 1], np.where(is_mitten, 0.9, 0.8) * r2[stub_owner, 1]])
    bl_owner = np.array([bl.node for bl in blobs], dtype=np.int64)
    if len(bl_owner) and (np.any(bl_owner < 0) or np.any(bl_owner >= n) or np.any(~skeleton.is_joint[bl_owner])):
        raise ValueError("build_body: every blob must be attached to a joint node")
    prims = _Primitives(
        a=a,
        b=b,
        ra=ra,
        rb=rb,
        seg_owner=owner,
        seg_end=np.concatenate([seg[:, 1], stub_owner]).astype(np.int64),
        blob_center=np.array([bl.center for bl in blobs], dtype=np.float64).reshape(-1, 3),
        blob_radii=np.array([bl.radii for bl in blobs], dtype=np.float64).reshape(-1, 3),
        blob_owner=bl_owner,
        blob_blend=np.array([np.nan if bl.blend is None else bl.blend for bl in blobs], dtype=np.float64),
        blob_color=[None if bl.color is None else tuple(bl.color) for bl in blobs],
    )
    if prims.n_seg + len(blobs) == 0:
        raise ValueError("build_body: the skeleton has no bone of non-zero length and no blob")
    return prims, height


def _primitive_distances(prims: _Primitives, points: np.ndarray) -> np.ndarray:
    """Signed distance of points to every primitive. ``(N, 3) -> (N, S + Bl)``."""
    p = np.asarray(points, dtype=np.float64)
    # capsules, all at once: (N, S)
    ba = prims.b - prims.a
    den = np.maximum(np.einsum("sc,sc->s", ba, ba), 1e-30)
    pa = p[:, None, :] - prims.a[None]
    t = np.clip(np.einsum("nsc,sc->ns", pa, ba) / den, 0.0, 1.0)
    d_seg = np.linalg.norm(pa - t[..., None] * ba, axis=-1) - (prims.ra + (prims.rb - prims.ra) * t)
    q = (p[:, None, :] - prims.blob_center[None]) / prims.blob_radii[None]
    k0 = np.linalg.norm(q, axis=-1)
    k1 = np.linalg.norm(q / prims.blob_radii[None], axis=-1)
    d_blob = k0 * (k0 - 1.0) / np.maximum(k1, 1e-12)
    return np.concatenate([d_seg, d_blob], axis=1)


def _connected(skeleton: Skeleton, P: np.ndarray, prims: _Primitives) -> np.ndarray:
    """Which primitives may melt into each other: ``(S + Bl, S + Bl) bool``.

    Two primitives are connected when the path along the skeleton between their joints is no longer than
    their two radii together: bones meeting at a joint, a thigh and the pelvis it hangs from, but not a
    hand and the thigh it rests against in an arms-down rest pose, nor an upper arm and the chest beside
    it. Unconnected primitives are kept apart by :func:`_carve` and never share skin weights.
    """
    n = skeleton.n_nodes
    parents = skeleton.parents
    bone = np.where(parents >= 0, np.linalg.norm(P - P[np.maximum(parents, 0)], axis=1), 0.0)
    # tree distances between all nodes: from the root, then through the lowest common ancestor
    depth = np.zeros(n)
    anc = np.eye(n, dtype=bool)  # anc[i, k]: k is i or an ancestor of i
    for i in range(n):  # parents[i] < i
        if parents[i] >= 0:
            depth[i] = depth[parents[i]] + bone[i]
            anc[i] |= anc[parents[i]]
    lca_depth = np.max(np.where(anc[:, None, :] & anc[None, :, :], depth[None, None, :], -np.inf), axis=2)
    tree = depth[:, None] + depth[None, :] - 2.0 * lca_depth
    ends = np.stack(
        [np.concatenate([prims.seg_owner, prims.blob_owner]), np.concatenate([prims.seg_end, prims.blob_owner])], 1
    )
    path = np.min(tree[ends[:, :, None, None], ends[None, None, :, :]].transpose(0, 2, 1, 3).reshape(
        len(ends), len(ends), 4), axis=2)  # fmt: skip
    size = prims.size
    return path <= size[:, None] + size[None, :] + 1e-12


def _carve(field: np.ndarray, D: np.ndarray, connected: np.ndarray, gap: float) -> np.ndarray:
    """Keep unconnected primitives ``gap`` apart: a slab of positive field on the bisector between them.

    At each point, ``i`` is the nearest primitive and ``j`` the nearest one not connected to it; within
    ``gap / 2`` of their bisector the field is raised to ``gap / 2 - (d_j - d_i) / 2`` (outside), except
    inside a primitive connected to both (a bridge such as the pelvis between two thighs).
    ``field (N,), D (N, P) -> (N,)``.
    """
    i = np.argmin(D, axis=1)
    far = np.where(connected[i], np.inf, D)
    j = np.argmin(far, axis=1)
    d_i = np.take_along_axis(D, i[:, None], axis=1)[:, 0]
    d_j = np.take_along_axis(far, j[:, None], axis=1)[:, 0]
    slab = 0.5 * gap - 0.5 * (d_j - d_i)
    bridge = np.min(np.where(connected[i] & connected[j], D, np.inf), axis=1)
    return np.where(slab > 0, np.maximum(field, np.minimum(slab, bridge)), field)


def _field_at(
    prims: _Primitives, points: np.ndarray, blend: float, connected: np.ndarray | None, gap: float
) -> np.ndarray:
    """The body's field at any points: the smooth unions of :func:`_field_on_grid`, then :func:`_carve`.

    ``(N, 3) -> (N,)``; ``connected`` None carves nothing.
    """
    D = _primitive_distances(prims, points)
    f = np.full(len(points), 1e9)
    for s in range(prims.n_seg):  # the same order as on the grid
        f = smooth_min(f, D[:, s], blend)
    for i in range(len(prims.blob_owner)):
        k = blend if np.isnan(prims.blob_blend[i]) else float(prims.blob_blend[i])
        f = smooth_min(f, D[:, prims.n_seg + i], k)
    return f if connected is None else _carve(f, D, connected, gap)


def _field_normals(
    prims: _Primitives, points: np.ndarray, blend: float, connected: np.ndarray | None, gap: float, h: float
) -> np.ndarray:
    """Unit outward normals from the field's gradient (central differences of step ``h``). ``(N, 3)``."""
    g = np.zeros((len(points), 3))
    for c in range(3):  # three axes
        e = np.zeros(3)
        e[c] = h
        g[:, c] = _field_at(prims, points + e, blend, connected, gap)
        g[:, c] -= _field_at(prims, points - e, blend, connected, gap)
    return g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-300)


def _field_on_grid(
    prims: _Primitives, axes: tuple[np.ndarray, np.ndarray, np.ndarray], blend: float, step: float
) -> np.ndarray:
    """The blended distance field sampled on the grid ``axes`` (x, y, z). ``(nx, ny, nz)`` float64.

    Each primitive is evaluated only on the sub-box it can influence (its bounds grown by the blend
    width); outside it the smooth minimum equals the plain minimum, which the box leaves unchanged.
    """
    xs, ys, zs = axes
    big = 10.0 * (xs[-1] - xs[0] + ys[-1] - ys[0] + zs[-1] - zs[0])
    field = np.full((len(xs), len(ys), len(zs)), big)

    def sub_box(lo: np.ndarray, hi: np.ndarray) -> tuple[slice, slice, slice]:
        return tuple(
            slice(int(np.searchsorted(ax, lo[i])), int(np.searchsorted(ax, hi[i], side="right")))
            for i, ax in enumerate(axes)
        )

    for s in range(prims.n_seg):  # a loop over bones (tens), each vectorised over its grid box
        r = max(prims.ra[s], prims.rb[s])
        margin = r + blend + 2 * step
        lo = np.minimum(prims.a[s], prims.b[s]) - margin
        hi = np.maximum(prims.a[s], prims.b[s]) + margin
        sl = sub_box(lo, hi)
        grid = np.stack(np.meshgrid(xs[sl[0]], ys[sl[1]], zs[sl[2]], indexing="ij"), axis=-1)
        d = capsule_distance(grid, prims.a[s], prims.b[s], prims.ra[s], prims.rb[s])
        field[sl] = smooth_min(field[sl], d, blend)
    for i in range(len(prims.blob_owner)):  # a loop over blobs (a handful)
        k = blend if np.isnan(prims.blob_blend[i]) else float(prims.blob_blend[i])
        margin = prims.blob_radii[i] + k + 2 * step
        sl = sub_box(prims.blob_center[i] - margin, prims.blob_center[i] + margin)
        grid = np.stack(np.meshgrid(xs[sl[0]], ys[sl[1]], zs[sl[2]], indexing="ij"), axis=-1)
        d = ellipsoid_distance(grid, prims.blob_center[i], prims.blob_radii[i])
        field[sl] = smooth_min(field[sl], d, k)
    return field


def _skin_weights(
    prims: _Primitives,
    D: np.ndarray,
    joints: np.ndarray,
    n_nodes: int,
    max_influences: int,
    connected: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Top-K smooth skin weights from primitive distances ``D (V, P)``.

    Each joint's distance is the smallest over its primitives; the nearest joint gets weight 1 and
    the others fade with ``(1 - (d - d_min) / band)^2`` where ``band`` is 60 % of the nearest
    primitive's radius, so the blend zone scales with the limb; with ``connected`` only primitives
    connected to the nearest one count. Returns packed bone indices
    ``(V, K) int64`` (into ``joints``) and weights ``(V, K) float64`` summing to 1.
    """
    owners = prims.owners
    if connected is not None:
        D = np.where(connected[np.argmin(D, axis=1)], D, np.inf)
    order = np.argsort(owners, kind="stable")
    uniq, starts = np.unique(owners[order], return_index=True)
    Dj = np.minimum.reduceat(D[:, order], starts, axis=1)  # (V, U) one column per owning joint
    nearest = np.argmin(D, axis=1)
    band = np.maximum(0.6 * prims.size[nearest], 1e-6)
    excess = (Dj - Dj.min(axis=1, keepdims=True)) / band[:, None]
    w = np.clip(1.0 - excess, 0.0, 1.0) ** 2
    k = min(max_influences, w.shape[1])
    top = np.argsort(-w, axis=1, kind="stable")[:, :k]
    tw = np.take_along_axis(w, top, axis=1)
    tw /= tw.sum(axis=1, keepdims=True)
    node_to_bone = np.full(n_nodes, -1, dtype=np.int64)
    node_to_bone[joints] = np.arange(len(joints))
    bone = node_to_bone[uniq[top]]
    if k < max_influences:  # pad to K columns with zero weights on bone 0
        pad = max_influences - k
        bone = np.concatenate([bone, np.zeros((len(bone), pad), dtype=np.int64)], axis=1)
        tw = np.concatenate([tw, np.zeros((len(tw), pad))], axis=1)
    return bone, tw


def _colors(
    prims: _Primitives, D: np.ndarray, points: np.ndarray, color: np.ndarray, paints: Sequence[Paint]
) -> np.ndarray:
    """Per-vertex RGBA: the colour of the nearest primitive (body colour by default), then paints."""
    own = np.array([False] + [c is not None for c in prims.blob_color])
    palette = np.array([color] + [color if c is None else c for c in prims.blob_color], dtype=np.float64)
    nearest = np.maximum(np.argmin(D, axis=1) - prims.n_seg + 1, 0)  # 0: a capsule or an uncoloured blob
    out = palette[nearest]
    paintable = ~own[nearest][:, None]
    for pt in paints:  # a handful of colour regions, each vectorised over vertices
        d = ellipsoid_distance(points, np.asarray(pt.center, float), np.asarray(pt.radii, float))
        alpha = np.clip(0.5 - d / max(pt.softness, 1e-9), 0.0, 1.0)[:, None] * paintable
        out = out * (1.0 - alpha) + np.asarray(pt.color, dtype=np.float64) * alpha
    return out


def build_body(
    skeleton: Skeleton,
    T_world_node_rest: np.ndarray,
    radius: np.ndarray | None = None,
    *,
    segments: np.ndarray | None = None,
    blobs: Sequence[Blob] = (),
    paints: Sequence[Paint] = (),
    blend: float | None = None,
    resolution: int = 96,
    max_triangles: int = 30_000,
    max_influences: int = 4,
    color: tuple[float, float, float, float] = DEFAULT_COLOR,
    separate: bool | None = None,
) -> SkinnedMesh:
    """Generate a closed, smooth, skinned body around a skeleton in its rest pose.

    Parameters
    ----------
    skeleton : Skeleton
    T_world_node_rest : (J, 4, 4) float
        World rest transform of every node (FK of the rest pose), metres.
    radius : (J,) or (J, 2) float or None
        Capsule radius (metres) of the bones each node owns (its segments to its children); a
        ``(J, 2)`` array gives the radius at the node and at the child (a tapered capsule). None
        chooses one: 20 % of the bone length clamped to [2 %, 5 %] of the skeleton's height, thicker
        along the trunk (torso, neck and head), for BVH skeletons.
    segments : (S, 2) int or None
        Explicit bones as (owner joint, end node) pairs; None uses every joint-to-child pair of
        non-zero length, plus a short stub beyond each leaf joint.
    blobs : sequence of Blob
        Extra ellipsoids (belly, head, eyes, hands) blended in after the capsules, in order.
    paints : sequence of Paint
        Colour-only regions (a lighter belly, a mouth).
    blend : float or None
        Smooth-union width, metres; None uses 3 % of the skeleton's height.
    resolution : int
        Grid cells along the longest side of the body's bounding box.
    max_triangles : int
        The grid is coarsened until the mesh has at most this many triangles.
    max_influences : int
        Skin influences per vertex (K).
    color : (4,) float
        Body RGBA in [0, 1].
    separate : bool or None
        Keep primitives that are far apart along the skeleton at least two grid cells apart and out of
        each other's skin weights (see :func:`_connected`), so that a hand resting on a thigh in the rest
        pose does not melt into it and tear when the limbs move. None: only for automatic segments (BVH
        skeletons, whose rest poses often hang the arms along the body); explicit designs are kept as
        drawn.

    Returns
    -------
    SkinnedMesh
        One part ``"body"`` (``node = -1``: generated, not held by a skeleton node). Positions in the
        world rest frame, faces counter-clockwise seen from outside, unit normals (the gradient of the
        distance field, smooth across the marching-cubes facets), colours, ``K``
        influences per vertex on the joint nodes (bones ordered as ``skeleton.joint_indices``),
        inverse bind = inverse rest world transform, no morph targets.

    Raises
    ------
    ValueError
        A skeleton of more than :data:`MAX_BODY_NODES` nodes, or one with no bone of non-zero length.
    """
    T = np.asarray(T_world_node_rest, dtype=np.float64)
    n = skeleton.n_nodes
    if n > MAX_BODY_NODES:
        raise ValueError(f"build_body: {n} nodes; a generated body supports at most {MAX_BODY_NODES}")
    if T.shape != (n, 4, 4):
        raise ValueError(f"build_body: T_world_node_rest must be ({n}, 4, 4), got {T.shape}")
    P = T[:, :3, 3]
    prims, height = _gather(skeleton, P, radius, segments, blobs)
    k = 0.03 * height if blend is None else float(blend)
    connected = _connected(skeleton, P, prims) if (segments is None if separate is None else separate) else None
    lo = np.concatenate([np.minimum(prims.a, prims.b) - np.maximum(prims.ra, prims.rb)[:, None],
                         prims.blob_center - prims.blob_radii]).min(axis=0) - k  # fmt: skip
    hi = np.concatenate([np.maximum(prims.a, prims.b) + np.maximum(prims.ra, prims.rb)[:, None],
                         prims.blob_center + prims.blob_radii]).max(axis=0) + k  # fmt: skip
    step = float(np.max(hi - lo)) / max(int(resolution), 8)
    for _ in range(6):  # coarsen until under the triangle budget (normally one pass)
        origin = lo - 2.5 * step
        counts = np.ceil((hi - lo) / step).astype(int) + 6
        axes = tuple(origin[i] + step * np.arange(counts[i]) for i in range(3))
        field = _field_on_grid(prims, axes, k, step)
        gap = 2.0 * step
        if connected is not None:  # the carve only raises the field, and by at most gap / 2
            near = np.flatnonzero(field.ravel() < 0.5 * gap)
            chunk = max(1024, _CARVE_FLOATS // (prims.n_seg + len(prims.blob_owner)))
            for c0 in range(0, len(near), chunk):  # chunks bound the (points, primitives) distances
                idx = np.unravel_index(near[c0 : c0 + chunk], field.shape)
                pts = np.stack([axes[0][idx[0]], axes[1][idx[1]], axes[2][idx[2]]], axis=1)
                field[idx] = _carve(field[idx], _primitive_distances(prims, pts), connected, gap)
        verts, faces, _, _ = marching_cubes(field, level=0.0, spacing=(step,) * 3, allow_degenerate=False)
        if len(faces) <= max_triangles:
            break
        step *= float(np.sqrt(len(faces) / max_triangles)) * 1.05
    verts = verts.astype(np.float64) + origin
    faces = faces.astype(np.int64)
    # orientation: counter-clockwise seen from outside means a positive signed volume
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    if np.einsum("ij,ij->i", a, np.cross(b, c)).sum() < 0:
        faces = faces[:, [0, 2, 1]]
    normals = _field_normals(prims, verts, k, connected, gap, 0.25 * step)
    facet = vertex_normals(verts, faces)
    bad = ~(np.einsum("ij,ij->i", normals, facet) > 0.2)  # a kink of the field (a carve's edge): use the mesh's
    normals[bad] = facet[bad]
    D = _primitive_distances(prims, verts)
    joints = skeleton.joint_indices
    bone_index, bone_weight = _skin_weights(prims, D, joints, n, max_influences, connected)
    colors = _colors(prims, D, verts, np.asarray(color, dtype=np.float64), paints)
    part = Part("body", 0, 0, -1, 0, len(verts), 0, len(faces), "body", True)
    return SkinnedMesh(
        positions=verts,
        normals=normals,
        faces=faces,
        uv=None,
        colors=colors,
        bone_index=bone_index,
        bone_weight=bone_weight,
        bone_node=joints.astype(np.int64),
        inverse_bind=invert_affine(T[joints]),
        morph_positions=np.zeros((0, len(verts), 3)),
        morph_names=(),
        morph_default=np.zeros(0),
        morph_node=np.zeros(0, dtype=np.int64),
        parts=(part,),
    )
