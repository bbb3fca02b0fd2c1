"""Example drawings for the demo and the tests: a character's visible lines redrawn as wobbly ink."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from drawover.view.camera import Camera
from drawover.view.lines import draw_lines
from drawover.view.render import RenderStyle, render_buffers


def wobble(points: np.ndarray, amplitude_px: float, wavelength_px: float, seed: int) -> np.ndarray:
    """Displace image points by a smooth random field (a few random sine waves). ``(N, 2) -> (N, 2)``.

    Points close together move together, so a line stays one continuous stroke that wanders a little,
    like a hand-drawn one.
    """
    rng = np.random.default_rng(seed)
    p = np.asarray(points, dtype=np.float64)
    out = p.copy()
    n_waves = 4
    for axis in range(2):
        k = rng.normal(size=(n_waves, 2))
        k *= 2 * np.pi / wavelength_px * rng.uniform(0.6, 1.4, (n_waves, 1)) / np.linalg.norm(k, axis=1, keepdims=True)
        phase = rng.uniform(0, 2 * np.pi, n_waves)
        out[:, axis] += amplitude_px / np.sqrt(n_waves) * np.sin(p @ k.T + phase).sum(axis=1)
    return out


def ink_drawing(
    camera: Camera,
    vertices_world: np.ndarray,
    faces: np.ndarray,
    colors: np.ndarray,
    *,
    weld: np.ndarray | None = None,
    seed: int = 0,
    wobble_px: float = 1.2,
    width_px: float = 2.6,
    ink=(0.08, 0.08, 0.16),
) -> np.ndarray:
    """The visible lines of a posed mesh drawn as slightly wobbly ink on white. ``-> (H, W, 3) uint8``."""
    fr = render_buffers(camera, vertices_world, faces, colors, RenderStyle(lines_only=True), weld=weld)
    seg = fr.lines.segments
    moved = wobble(seg.reshape(-1, 2), wobble_px, 60.0, seed).reshape(seg.shape)
    cov = draw_lines(moved, (camera.height, camera.width), width_px)
    ink = np.asarray(ink, dtype=np.float64)
    rgb = 1.0 - cov[..., None] * (1.0 - ink)
    return np.round(np.clip(rgb, 0, 1) * 255).astype(np.uint8)


# --------------------------------------------------------------------------------------------------
# Synthetic drawings with a known answer (for the correspondence tests and benchmarks)
# --------------------------------------------------------------------------------------------------

#: Centreline sample spacing of synthetic strokes, pixels.
SAMPLE_PX = 0.5


def bounded_wobble(points: np.ndarray, amplitude_px: float, wavelength_px: float, seed: int) -> np.ndarray:
    """A smooth random displacement field whose length never exceeds ``amplitude_px``. ``(N, 2) -> (N, 2)``.

    Four random plane waves per axis (as in :func:`wobble`) give a raw field ``r`` with a standard deviation
    of about 1.2 per axis; the displacement is ``amplitude * r / sqrt(1 + |r|^2)``, which is smooth, has
    length below ``amplitude`` everywhere and reaches 0.7–0.9 of it over much of the image.

    Parameters
    ----------
    points : (N, 2) float
        Image positions, pixels.
    amplitude_px : float
        Bound on the displacement's length.
    wavelength_px : float
        Typical wavelength of the waves (the field changes little over a tenth of it).
    seed : int

    Returns
    -------
    (N, 2) float64
        The displacement (add it to ``points``).
    """
    rng = np.random.default_rng(seed)
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    n_waves = 4
    raw = np.zeros_like(p)
    for axis in range(2):
        k = rng.normal(size=(n_waves, 2))
        k *= 2 * np.pi / wavelength_px * rng.uniform(0.6, 1.4, (n_waves, 1)) / np.linalg.norm(k, axis=1, keepdims=True)
        phase = rng.uniform(0, 2 * np.pi, n_waves)
        raw[:, axis] = 1.2 * np.sqrt(2.0 / n_waves) * np.sin(p @ k.T + phase).sum(axis=1)
    return amplitude_px * raw / np.sqrt(1.0 + np.sum(raw * raw, axis=1, keepdims=True))


@dataclass(frozen=True)
class DrawingStyle:
    """How a synthetic drawing is drawn (see :func:`synthetic_drawing`).

    Attributes
    ----------
    width_px : (2,) float
        Range of stroke widths; each stroke has a base width in it, varies by ``width_variation`` along its
        length and tapers at its ends, always staying inside the range.
    width_variation : float
        Relative amplitude of the width's variation along a stroke.
    wobble_px : float
        Bound on the distance of a stroke's centreline from the true line.
    wobble_wavelength_px : float
    gap_fraction : float
        Fraction of every outline stroke's centreline length erased, in 1–3 gaps.
    extra_strokes : int
        How many groups of interior strokes (hatching or short curves) to try to place inside the body.
    extra_clearance_px : float
        Every point of an interior stroke's ink stays at least this far from every true line.
    stray_strokes : int
        How many stray strokes to try to place: short strokes outside the body, near its outline, that no line
        of the character explains (a slip of the pen). Their ink keeps ``extra_clearance_px`` from every true
        line too. They are neither lines (left out of :meth:`SyntheticDrawing.line_points`) nor interior strokes
        (:attr:`SyntheticDrawing.stray_xy`, not ``extra_xy``). Default 0: none, and the drawing is exactly as
        without the option.
    stray_length_px : (2,) float
        Range of the stray strokes' lengths, pixels.
    ink_rgb : (3,) float in [0, 1]
        Ink colour of the white-paper and SVG variants.
    layer_rgb : (3,) float in [0, 1]
        Stroke colour of the transparent-layer variant (deliberately not black).
    """

    width_px: tuple[float, float] = (1.0, 6.0)
    width_variation: float = 0.25
    wobble_px: float = 1.5
    wobble_wavelength_px: float = 50.0
    gap_fraction: float = 0.10
    extra_strokes: int = 10
    extra_clearance_px: float = 8.0
    stray_strokes: int = 0
    stray_length_px: tuple[float, float] = (12.0, 30.0)
    ink_rgb: tuple[float, float, float] = (0.08, 0.08, 0.16)
    layer_rgb: tuple[float, float, float] = (0.45, 0.12, 0.10)


@dataclass(frozen=True, eq=False)
class SyntheticDrawing:
    """A drawing made from known lines, in four file variants, with the truth for every stroke point.

    Outline strokes are the visible lines of the true target frame, chained into strokes and sampled every
    :data:`SAMPLE_PX` along them. Their arrays have one row per centreline sample (erased ones included).
    Each sample's true mesh point is a weighted sum of up to six mesh vertices (a point on the chord
    between two consecutive line points, each a barycentric point of a triangle or an edge):
    ``sum_k bary[:, k] * V[vertex[:, k]]`` (:meth:`mesh_points`).

    Attributes
    ----------
    shape : (H, W)
    xy : (N, 2) float64
        Drawn centreline of the outline strokes: ``true_xy`` moved by the wobble field.
    true_xy : (N, 2) float64
        The true line point each sample was drawn from (on the target frame's visible lines).
    vertex : (N, 6) int64
        Mesh vertex ids of the true mesh point of each sample.
    bary : (N, 6) float64
        Their weights (non-negative, summing to 1).
    kind : (N,) int8
        Line kind (:data:`~drawover.view.lines.SILHOUETTE`, ``CREASE``, ``BOUNDARY``).
    stroke : (N,) int64
        Stroke id of each sample; samples of one stroke are consecutive, in drawing order.
    arclength : (N,) float64
        Distance of each sample from its stroke's start along the true line, pixels.
    width : (N,) float64
        Stroke width at each sample, pixels.
    erased : (N,) bool
        Samples inside a gap: no ink there (the ink stops exactly at the gap's ends).
    inked : (N,) bool
        Samples that lay ink (outside every gap by their radius plus half a pixel, so round caps end at
        the gap's ends).
    extra_xy : (M, 2) float64
        Centreline of the interior strokes (which belong to no line).
    extra_width : (M,) float64
    extra_stroke : (M,) int64
    coverage : (H, W) float32
        Ink coverage in [0, 1] of all strokes (the other variants are made from it).
    rgb : (H, W, 3) uint8
        Ink on white paper.
    rgba : (H, W, 4) uint8
        Strokes in ``layer_rgb`` on a transparent layer (straight alpha = coverage; 0 off the strokes).
    scan : (H, W, 3) uint8
        Grey paper scan simulation, decoded from ``scan_jpeg``.
    scan_jpeg : bytes
        The scan as a JPEG file.
    svg : str
        The same strokes as SVG ``<path>`` elements (one per piece of at most ~8 px, so that the width
        can vary along a stroke), in ``<g class="outline">`` and ``<g class="extra">``.
    svg_paths : int
        How many ``<path>`` elements ``svg`` has.
    wobble_px, wobble_wavelength_px : float
    seed : int
    stray_xy : (K, 2) float64
        Centreline of the stray strokes (``DrawingStyle.stray_strokes``: outside the body, belonging to no line).
    stray_width : (K,) float64
    stray_stroke : (K,) int64
    """

    shape: tuple[int, int]
    xy: np.ndarray
    true_xy: np.ndarray
    vertex: np.ndarray
    bary: np.ndarray
    kind: np.ndarray
    stroke: np.ndarray
    arclength: np.ndarray
    width: np.ndarray
    erased: np.ndarray
    inked: np.ndarray
    extra_xy: np.ndarray
    extra_width: np.ndarray
    extra_stroke: np.ndarray
    coverage: np.ndarray
    rgb: np.ndarray
    rgba: np.ndarray
    scan: np.ndarray
    scan_jpeg: bytes
    svg: str
    svg_paths: int
    wobble_px: float
    wobble_wavelength_px: float
    seed: int
    stray_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    stray_width: np.ndarray = field(default_factory=lambda: np.zeros(0))
    stray_stroke: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))

    @property
    def n_strokes(self) -> int:
        """Number of outline strokes."""
        return int(self.stroke.max()) + 1 if len(self.stroke) else 0

    def mesh_points(self, vertices: np.ndarray) -> np.ndarray:
        """The samples' true mesh points on a pose of the mesh. ``(V, 3) -> (N, 3)``."""
        v = np.asarray(vertices, dtype=np.float64)
        return np.einsum("nk,nkc->nc", self.bary, v[self.vertex])

    def drawn_xy(self, true_xy: np.ndarray) -> np.ndarray:
        """Where this drawing puts true image positions: ``p + wobble(p)``. ``(N, 2) -> (N, 2)``.

        This is the true drawing position of any mesh point of the target frame: project the point,
        then apply this.
        """
        p = np.asarray(true_xy, dtype=np.float64).reshape(-1, 2)
        return p + bounded_wobble(p, self.wobble_px, self.wobble_wavelength_px, self.seed)

    def line_points(self) -> np.ndarray:
        """The drawing's lines for metrics: every outline centreline sample, gaps included. ``(N, 2)``.

        The extra interior strokes are not lines of the character and are left out; the gaps are erased
        ink, not missing line, so their centreline counts.
        """
        return self.xy

    def write(self, folder: str | Path, stem: str = "drawing") -> dict[str, Path]:
        """Write the four variants into ``folder`` (created if needed), each atomically.

        Returns
        -------
        dict
            ``{"png": stem.png, "rgba": stem_layer.png, "scan": stem_scan.jpg, "svg": stem.svg}``.
        """
        from drawover.io.files import atomic_write_bytes, atomic_write_text
        from drawover.io.images import write_png

        d = Path(folder)
        d.mkdir(parents=True, exist_ok=True)
        out = {
            "png": d / f"{stem}.png",
            "rgba": d / f"{stem}_layer.png",
            "scan": d / f"{stem}_scan.jpg",
            "svg": d / f"{stem}.svg",
        }
        write_png(out["png"], self.rgb)
        write_png(out["rgba"], self.rgba)
        atomic_write_bytes(out["scan"], self.scan_jpeg)
        atomic_write_text(out["svg"], self.svg)
        return out


def synthetic_drawing(
    camera: Camera,
    vertices_world: np.ndarray,
    faces: np.ndarray,
    colors: np.ndarray,
    *,
    weld: np.ndarray | None = None,
    style: DrawingStyle = DrawingStyle(),  # noqa: B008 - frozen
    seed: int = 0,
) -> SyntheticDrawing:
    """Redraw the visible lines of a posed mesh as an animator would, and keep the truth.

    The lines are the renderer's visible silhouettes, creases and boundaries
    (:func:`~drawover.view.render.render_buffers`, lines-only style), chained through the mesh vertices they
    share into strokes (a stroke ends where a line ends, branches or changes visibility). Each stroke gets
    a width in ``style.width_px`` varying along it, the centreline is moved by :func:`bounded_wobble`
    (``style.wobble_px``), ``style.gap_fraction`` of its length is erased in 1–3 gaps, and groups of short
    hatching lines and curves are added inside the body, away from every line.

    Parameters
    ----------
    camera : Camera
    vertices_world : (V, 3) float
        The frame the drawing shows (e.g. the true stylized frame of a ground-truth case).
    faces : (F, 3) int
    colors : (V, 4), (V, 3) or (4,) float
        Only passed to the renderer.
    weld : (V,) int, optional
        :func:`~drawover.geometry.mesh.weld_by_position` of the bind mesh (as the pipeline uses).
    style : DrawingStyle
    seed : int
        Everything random (widths, wobble, gaps, interior strokes, paper) follows from it.

    Returns
    -------
    SyntheticDrawing
    """
    H, W = camera.height, camera.width
    rng = np.random.default_rng(seed)
    fr = render_buffers(camera, vertices_world, faces, colors, RenderStyle(lines_only=True), weld=weld)
    seg, key, mv, mb, kind_s = _line_segments(fr)
    order, flip, chain = _chain_segments(seg, key)
    # oriented segments, in stroke order
    seg, mv, mb, kind_s = seg[order], mv[order], mb[order], kind_s[order]
    seg = np.where(flip[:, None, None], seg[:, ::-1], seg)
    mv = np.where(flip[:, None, None], mv[:, ::-1], mv)
    mb = np.where(flip[:, None, None], mb[:, ::-1], mb)
    true_xy, vertex, bary, kind, stroke, s = _sample_chains(seg, mv, mb, kind_s, chain)
    n_strokes = int(chain.max()) + 1 if len(chain) else 0
    length = np.zeros(n_strokes)
    np.maximum.at(length, stroke, s)
    lo, hi = style.width_px
    width = _stroke_widths(rng, stroke, s, length, lo, hi, style.width_variation)
    erased, inked = _gaps(rng, stroke, s, length, width, style.gap_fraction)
    xy = true_xy + bounded_wobble(true_xy, style.wobble_px, style.wobble_wavelength_px, seed)

    # interior strokes: inside the body, clear of every true line
    ex_xy, ex_w, ex_id = _extra_strokes(rng, fr.buffers.face_id >= 0, true_xy, style)
    ex_xy = ex_xy + bounded_wobble(ex_xy, style.wobble_px, style.wobble_wavelength_px, seed)

    # stray strokes: outside the body, near it; their own random stream, so none leaves the rest as it was
    st_xy, st_w, st_id = _stray_strokes(np.random.default_rng((seed, 1)), fr.buffers.face_id >= 0, true_xy, style)

    pts = np.concatenate([xy[inked], ex_xy, st_xy])
    rad = 0.5 * np.concatenate([width[inked], ex_w, st_w])
    cov = _disc_coverage(pts, rad, (H, W))

    ink = np.asarray(style.ink_rgb, dtype=np.float64)
    rgb = np.round(np.clip(1.0 - cov[..., None] * (1.0 - ink), 0, 1) * 255).astype(np.uint8)
    layer = np.asarray(style.layer_rgb, dtype=np.float64)
    rgba = np.zeros((H, W, 4), np.uint8)
    a8 = np.round(cov * 255).astype(np.uint8)
    rgba[..., :3] = np.where(a8[..., None] > 0, np.round(layer * 255).astype(np.uint8), 0)
    rgba[..., 3] = a8
    scan_jpeg = _paper_scan(cov, rng)
    from io import BytesIO

    from PIL import Image

    with Image.open(BytesIO(scan_jpeg)) as im:
        scan = np.asarray(im.convert("RGB"))
    groups = [(xy, width, stroke, inked, "outline"), (ex_xy, ex_w, ex_id, np.ones(len(ex_xy), bool), "extra")]
    if len(st_xy):
        groups.append((st_xy, st_w, st_id, np.ones(len(st_xy), bool), "stray"))
    svg, n_paths = _svg((H, W), groups, ink)
    return SyntheticDrawing(
        shape=(H, W),
        xy=xy,
        true_xy=true_xy,
        vertex=vertex,
        bary=bary,
        kind=kind,
        stroke=stroke,
        arclength=s,
        width=width,
        erased=erased,
        inked=inked,
        extra_xy=ex_xy,
        extra_width=ex_w,
        extra_stroke=ex_id,
        coverage=cov,
        rgb=rgb,
        rgba=rgba,
        scan=scan,
        scan_jpeg=scan_jpeg,
        svg=svg,
        svg_paths=n_paths,
        wobble_px=float(style.wobble_px),
        wobble_wavelength_px=float(style.wobble_wavelength_px),
        seed=int(seed),
        stray_xy=st_xy,
        stray_width=st_w,
        stray_stroke=st_id,
    )


def _line_segments(fr):
    """The visible lines of a render as segments with mesh points at both ends.

    Uses the render's chains (smooth silhouettes, ``fr.chains``) when it has them, else its face-pair
    segments (``fr.lines``). Returns ``segments (S, 2, 2)``, ``key (S, 2)`` (an id shared by segment ends
    that are one line point, -1 for an end shared with nothing), ``vertex (S, 2, 3)``, ``bary (S, 2, 3)``
    and ``kind (S,)``.
    """
    chains = getattr(fr, "chains", None)
    if chains is not None:
        P = len(chains.xy)
        if P == 0:
            z = np.zeros
            return z((0, 2, 2)), z((0, 2), np.int64), z((0, 2, 3), np.int64), z((0, 2, 3)), z(0, np.int8)
        nxt = np.arange(1, P + 1)
        last = chains.start[1:] - 1
        nxt[last] = np.where(chains.closed, chains.start[:-1], -1)
        i = np.flatnonzero(nxt >= 0)
        j = nxt[i]
        kind = np.repeat(np.asarray(chains.kind, np.int8), np.diff(chains.start))[i]
        return (np.stack([chains.xy[i], chains.xy[j]], axis=1), np.stack([i, j], axis=1).astype(np.int64),
                np.stack([chains.vertex[i], chains.vertex[j]], axis=1).astype(np.int64),
                np.stack([chains.bary[i], chains.bary[j]], axis=1), kind)  # fmt: skip
    lines = fr.lines
    edge, t = lines.edge, lines.t
    eps = 1e-6
    key = np.where(t <= eps, edge[:, :1], np.where(t >= 1 - eps, edge[:, 1:], -1)).astype(np.int64)
    vertex = np.broadcast_to(np.stack([edge[:, 0], edge[:, 1], edge[:, 0]], axis=1)[:, None], (len(t), 2, 3))
    bary = np.stack([1.0 - t, t, np.zeros_like(t)], axis=2)
    return lines.segments, key, np.ascontiguousarray(vertex), bary, lines.kind


def _chain_segments(
    segments: np.ndarray, key: np.ndarray, join_px: float = 1.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Order line segments into strokes, the way one would draw them.

    Segment ends with the same ``key`` (>= 0) are one line point (a mesh vertex, a chain point). Ends on
    one point are paired: two ends continue each other; at a point with more, the two ends that continue
    most straight are paired first (then the next two), as a hand follows the smoother way through a
    junction. Ends left over (cut by a visibility change, or the odd one at a junction) are joined to
    another left-over end within ``join_px``, nearest first. Returns ``order (S,)`` (segment ids in stroke
    order), ``flip (S,)`` (walk the segment from its second end to its first) and ``chain (S,)`` (stroke
    id, in order).
    """
    S = len(segments)
    if S == 0:
        return np.zeros(0, np.int64), np.zeros(0, bool), np.zeros(0, np.int64)
    key = np.asarray(key, np.int64).reshape(-1)
    pos = segments.reshape(-1, 2)  # end j of segment s is row 2 s + j
    away = (segments[:, ::-1] - segments).reshape(-1, 2)  # from each end towards the segment's other end
    away /= np.maximum(np.linalg.norm(away, axis=1, keepdims=True), 1e-12)
    partner = np.full(2 * S, -1, np.int64)
    on = np.flatnonzero(key >= 0)
    by = on[np.argsort(key[on], kind="stable")]
    _, start, count = np.unique(key[by], return_index=True, return_counts=True)
    two = start[count == 2]
    i0, i1 = by[two], by[two + 1]
    ok = (i0 // 2) != (i1 // 2)
    partner[i0[ok]], partner[i1[ok]] = i1[ok], i0[ok]
    for st, n in zip(start[count > 2], count[count > 2], strict=True):  # junctions: few, loop over them
        ends = list(by[st : st + n])
        while len(ends) >= 2:
            e = np.array(ends)
            cos = away[e] @ away[e].T
            cos[np.arange(len(e)), np.arange(len(e))] = np.inf
            cos[(e[:, None] // 2) == (e[None, :] // 2)] = np.inf
            i, j = np.unravel_index(int(np.argmin(cos)), cos.shape)
            if not np.isfinite(cos[i, j]):
                break
            partner[e[i]], partner[e[j]] = e[j], e[i]
            ends = [x for k, x in enumerate(ends) if k not in (i, j)]
    loose = np.flatnonzero(partner < 0)
    if len(loose) > 1 and join_px > 0:
        from scipy.spatial import cKDTree

        pairs = cKDTree(pos[loose]).query_pairs(join_px, output_type="ndarray")
        if len(pairs):
            a, b = loose[pairs[:, 0]], loose[pairs[:, 1]]
            dist = np.linalg.norm(pos[a] - pos[b], axis=1)
            for k in np.argsort(dist, kind="stable"):
                if partner[a[k]] < 0 and partner[b[k]] < 0 and a[k] // 2 != b[k] // 2:
                    partner[a[k]], partner[b[k]] = b[k], a[k]
    partner = partner.reshape(S, 2)
    visited = np.zeros(S, bool)
    order: list[int] = []
    flip: list[bool] = []
    chain: list[int] = []
    n_chain = 0
    # open strokes are walked from one of their ends; what is left afterwards are closed loops
    starts = np.concatenate([np.flatnonzero((partner[:, 0] < 0) | (partner[:, 1] < 0)), np.arange(S)])
    for s0 in starts:
        if visited[s0]:
            continue
        s, rev = int(s0), bool(partner[s0, 1] < 0 and partner[s0, 0] >= 0)
        while True:
            visited[s] = True
            order.append(s)
            flip.append(rev)
            chain.append(n_chain)
            nxt = partner[s, 0 if rev else 1]
            if nxt < 0 or visited[nxt // 2]:
                break
            s, rev = int(nxt // 2), bool(nxt % 2 == 1)  # entering at end 1 means walking it reversed
        n_chain += 1
    return np.array(order, np.int64), np.array(flip, bool), np.array(chain, np.int64)


def _sample_chains(seg, mv, mb, kind, chain):
    """Sample oriented, chained segments every ~:data:`SAMPLE_PX` (each chain's last end included).

    ``mv (S, 2, 3)``, ``mb (S, 2, 3)`` are the mesh points at the segments' ends. Returns ``xy (N, 2)``,
    ``vertex (N, 6)``, ``bary (N, 6)``, ``kind (N,)``, ``stroke (N,)``, ``arclength (N,)``.
    """
    if len(seg) == 0:
        z = np.zeros
        return z((0, 2)), z((0, 6), np.int64), z((0, 6)), z(0, np.int8), z(0, np.int64), z(0)
    length = np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1)
    n = np.maximum(1, np.ceil(length / SAMPLE_PX)).astype(np.int64)
    last = np.r_[chain[1:] != chain[:-1], True]  # last segment of its chain also emits its end point
    n_emit = n + last
    sid = np.repeat(np.arange(len(seg)), n_emit)
    k = np.arange(n_emit.sum()) - (np.cumsum(n_emit) - n_emit)[sid]
    u = k / n[sid]
    xy = seg[sid, 0] + u[:, None] * (seg[sid, 1] - seg[sid, 0])
    vertex = mv[sid].reshape(-1, 6)
    bary = np.concatenate([(1.0 - u)[:, None] * mb[sid, 0], u[:, None] * mb[sid, 1]], axis=1)
    # arc length: cumulative within the chain
    cum = np.cumsum(length)
    first_of_chain = np.r_[True, chain[1:] != chain[:-1]]
    chain_start = np.maximum.accumulate(np.where(first_of_chain, np.arange(len(seg)), 0))
    before = cum - length - (cum - length)[chain_start]
    s = before[sid] + u * length[sid]
    return xy, vertex, bary, kind[sid], chain[sid], s


def _stroke_widths(rng, stroke, s, length, lo, hi, variation):
    """Per-sample width: a base width per stroke, a slow sine along it, tapered ends, inside ``[lo, hi]``."""
    n = len(length)
    base = lo + (hi - lo) * rng.uniform(0.06, 0.9, n)
    lam = rng.uniform(40.0, 120.0, n)
    phase = rng.uniform(0, 2 * np.pi, n)
    w = base[stroke] * (1.0 + variation * np.sin(2 * np.pi * s / lam[stroke] + phase[stroke]))
    end = np.minimum(s, length[stroke] - s)
    taper = 0.55 + 0.45 * np.clip(end / 6.0, 0.0, 1.0)
    return np.clip(w * taper, lo, hi)


def _gaps(rng, stroke, s, length, width, fraction):
    """Erase ``fraction`` of every stroke in 1–3 gaps.

    Returns ``erased`` (centreline inside a gap) and ``inked`` (samples that are drawn: outside every gap
    by their own radius plus half a pixel, so that round caps end exactly at the gap).
    """
    n = len(length)
    if fraction <= 0:
        return np.zeros(len(s), bool), np.ones(len(s), bool)
    n_gap = 1 + (length > 80.0) + (length > 200.0)
    g_len = fraction * length / n_gap
    # gap j of a stroke lies in the j-th of n_gap equal parts, away from the part's ends
    j = np.arange(3)
    part = length[:, None] / n_gap[:, None]
    room = np.maximum(part - g_len[:, None], 0.0)
    g0 = j[None] * part + room * rng.uniform(0.15, 0.85, (n, 3))
    valid = j[None] < n_gap[:, None]
    g0 = np.where(valid, g0, np.inf)
    g1 = g0 + g_len[:, None]
    ss = s[:, None]
    erased = np.any((ss >= g0[stroke]) & (ss <= g1[stroke]), axis=1)
    pad = (0.5 * width + 0.5)[:, None]
    near = np.any((ss >= g0[stroke] - pad) & (ss <= g1[stroke] + pad), axis=1)
    return erased, ~near


def _extra_strokes(rng, inside: np.ndarray, line_xy: np.ndarray, style: DrawingStyle):
    """Groups of short hatching lines and curves inside the body, all ink ``extra_clearance_px`` from lines.

    Returns centreline samples ``(M, 2)``, widths ``(M,)`` and stroke ids ``(M,)``.
    """
    H, W = inside.shape
    empty = (np.zeros((0, 2)), np.zeros(0), np.zeros(0, np.int64))
    if style.extra_strokes <= 0 or not inside.any():
        return empty
    dist = _line_distance(line_xy, (H, W))
    # a pixel's distance is within ~0.71 px of the distance of any point in it to the nearest line point
    margin = style.extra_clearance_px + style.wobble_px + 1.0
    max_w = 3.0
    cand = np.flatnonzero((inside & (dist >= margin + 0.5 * max_w + 3.0)).reshape(-1))
    if len(cand) == 0:
        return empty
    xs, ws, ids = [], [], []
    n_id = n_groups = 0
    for _attempt in range(10 * style.extra_strokes):
        if n_groups >= style.extra_strokes:
            break
        c = cand[rng.integers(len(cand))]
        centre = np.array([c % W + 0.5, c // W + 0.5])
        theta = rng.uniform(0, np.pi)
        d = np.array([np.cos(theta), np.sin(theta)])
        nrm = np.array([-d[1], d[0]])
        if rng.uniform() < 0.6:  # hatching: 3-5 parallel short lines
            m = int(rng.integers(3, 6))
            length = rng.uniform(8.0, 16.0)
            u = np.arange(0.0, length + 1e-9, SAMPLE_PX) - 0.5 * length
            offs = (np.arange(m) - 0.5 * (m - 1)) * rng.uniform(3.5, 5.0)
            group = [centre + o * nrm + u[:, None] * d for o in offs]
        else:  # a short curve: an arc whose middle is at the centre
            r = rng.uniform(10.0, 20.0)
            span = rng.uniform(np.pi / 3, 2 * np.pi / 3)
            a = theta - 0.5 * span + np.arange(0.0, span * r, SAMPLE_PX) / r
            arc = np.stack([np.cos(a), np.sin(a)], axis=1) - np.array([np.cos(theta), np.sin(theta)])
            group = [centre + r * arc]
        pts = np.concatenate(group)
        q = np.floor(pts).astype(np.int64)
        if np.any((q < 0) | (q >= [W, H])):
            continue
        if not np.all(inside[q[:, 1], q[:, 0]]) or np.min(dist[q[:, 1], q[:, 0]]) < margin + 0.5 * max_w:
            continue
        for g in group:
            w = rng.uniform(1.0, max_w)
            xs.append(g)
            ws.append(np.full(len(g), w))
            ids.append(np.full(len(g), n_id, np.int64))
            n_id += 1
        n_groups += 1
    if not xs:
        return empty
    return np.concatenate(xs), np.concatenate(ws), np.concatenate(ids)


def _line_distance(line_xy: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Pixels from each pixel centre to the nearest pixel holding a line sample ``line_xy (N, 2)``. ``-> (H, W)``.

    A pixel's value is within ~0.71 px of the distance of any point in it to the nearest line point.
    """
    from scipy.ndimage import distance_transform_edt

    H, W = shape
    on_line = np.zeros((H, W), bool)
    if len(line_xy):
        px = np.clip(np.floor(line_xy).astype(np.int64), [0, 0], [W - 1, H - 1])
        on_line[px[:, 1], px[:, 0]] = True
    return distance_transform_edt(~on_line)


def _stray_strokes(rng, inside: np.ndarray, line_xy: np.ndarray, style: DrawingStyle, near_px: float = 30.0):
    """``style.stray_strokes`` short strokes outside the body that no line explains, each near the outline.

    Each is a gentle arc (or nearly straight) of a length in ``style.stray_length_px`` centred within ``near_px``
    beyond the clearance of the nearest true line (where a tracer looking for the outline could take it); all of
    its ink lies inside the image, off the body's coverage and ``extra_clearance_px`` (plus the wobble) from
    every true line. Placements that break this are redrawn (up to 20 tries a stroke; a stroke that finds no
    place is left out). Returns centreline samples ``(K, 2)``, widths ``(K,)`` and stroke ids ``(K,)``.
    """
    H, W = inside.shape
    empty = (np.zeros((0, 2)), np.zeros(0), np.zeros(0, np.int64))
    if style.stray_strokes <= 0 or len(line_xy) == 0:
        return empty
    dist = _line_distance(line_xy, (H, W))
    max_w = 3.0
    margin = style.extra_clearance_px + style.wobble_px + 1.0 + 0.5 * max_w
    cand = np.flatnonzero((~inside & (dist >= margin + 2.0) & (dist <= margin + near_px)).reshape(-1))
    if len(cand) == 0:
        return empty
    lo, hi = style.stray_length_px
    xs, ws, ids = [], [], []
    for _attempt in range(20 * style.stray_strokes):
        if len(xs) >= style.stray_strokes:
            break
        c = cand[rng.integers(len(cand))]
        centre = np.array([c % W + 0.5, c // W + 0.5])
        length = rng.uniform(lo, hi)
        theta = rng.uniform(0, 2 * np.pi)
        r = length * rng.uniform(1.0, 6.0)  # radius of the arc: from a clear hook to nearly straight
        a = theta + (np.arange(0.0, length + 1e-9, SAMPLE_PX) - 0.5 * length) / r
        pts = centre + r * (np.stack([np.sin(a), -np.cos(a)], axis=1) - [np.sin(theta), -np.cos(theta)])
        q = np.floor(pts).astype(np.int64)
        if np.any((q < 0) | (q >= [W, H])):
            continue
        if np.any(inside[q[:, 1], q[:, 0]]) or np.min(dist[q[:, 1], q[:, 0]]) < margin:
            continue
        xs.append(pts)
        ws.append(np.full(len(pts), rng.uniform(1.5, max_w)))
        ids.append(np.full(len(pts), len(ids), np.int64))
    if not xs:
        return empty
    return np.concatenate(xs), np.concatenate(ws), np.concatenate(ids)


def _disc_coverage(points: np.ndarray, radius: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Anti-aliased ink of discs swept along densely sampled centrelines. ``-> (H, W) float32``.

    Each pixel's coverage is ``max_i clip(r_i + 0.5 - |c - p_i|, 0, 1)`` over the samples ``p_i`` (radius
    ``r_i``), ``c`` the pixel centre; with samples every half pixel this is the constant-width stroke of
    :func:`~drawover.view.lines.draw_lines` where the width is constant.
    """
    H, W = shape
    out = np.zeros(H * W, np.float32)
    if len(points) == 0:
        return out.reshape(H, W)
    reach = int(np.ceil(float(radius.max()) + 1.0))
    o = np.arange(-reach, reach + 1)
    ox, oy = np.meshgrid(o, o)
    ox, oy = ox.reshape(-1), oy.reshape(-1)
    step = max(1, 4_000_000 // len(ox))
    for i in range(0, len(points), step):  # chunks bound the memory, not a per-pixel loop
        p, r = points[i : i + step], radius[i : i + step]
        bx = np.floor(p[:, 0]).astype(np.int64)[:, None] + ox[None]
        by = np.floor(p[:, 1]).astype(np.int64)[:, None] + oy[None]
        d = np.hypot(bx + 0.5 - p[:, :1], by + 0.5 - p[:, 1:])
        c = np.clip(r[:, None] + 0.5 - d, 0.0, 1.0)
        ok = (c > 0) & (bx >= 0) & (bx < W) & (by >= 0) & (by < H)
        np.maximum.at(out, (by * W + bx)[ok], c[ok].astype(np.float32))
    return out.reshape(H, W)


def _paper_scan(coverage: np.ndarray, rng: np.random.Generator, quality: int = 82) -> bytes:
    """A grey paper scan of the ink: grey paper, uneven light, grain, softened strokes, JPEG compressed."""
    from io import BytesIO

    from PIL import Image
    from scipy.ndimage import gaussian_filter

    H, W = coverage.shape
    y, x = np.mgrid[0:H, 0:W].astype(np.float64)
    u, v = (x + 0.5) / W - 0.5, (y + 0.5) / H - 0.5
    # light: a ramp from one corner (a lamp beside the scanner lid) and a darker rim
    ang = rng.uniform(0, 2 * np.pi)
    light = 0.93 + 0.12 * (np.cos(ang) * u + np.sin(ang) * v) * 2 - 0.22 * (u * u + v * v)
    paper = np.array([0.80, 0.785, 0.75]) + rng.uniform(-0.03, 0.03)
    grain = gaussian_filter(rng.normal(0.0, 0.045, (H, W)), 0.7) + gaussian_filter(rng.normal(0.0, 0.25, (H, W)), 6.0)
    soft = gaussian_filter(coverage.astype(np.float64), 0.6)
    soft = np.clip(soft * 1.15, 0.0, 1.0)
    pressure = 0.82 + 0.12 * gaussian_filter(rng.normal(0.0, 1.0, (H, W)), 10.0) * 8.0
    darkness = np.clip(soft * np.clip(pressure, 0.6, 0.95), 0.0, 1.0)
    ink = np.array([0.12, 0.11, 0.13])
    img = (paper * (1.0 - darkness[..., None]) + ink * darkness[..., None]) * (light + grain)[..., None]
    img += rng.normal(0.0, 0.008, img.shape)
    arr = np.round(np.clip(img, 0.0, 1.0) * 255).astype(np.uint8)
    buf = BytesIO()
    Image.fromarray(arr).save(buf, format="JPEG", quality=quality)
    return buf.getvalue()


def _svg(shape: tuple[int, int], groups, ink: np.ndarray, piece_px: float = 8.0) -> tuple[str, int]:
    """SVG text of the strokes: each drawn run split into pieces of about ``piece_px``, one ``<path>`` each.

    ``groups`` is a list of ``(xy, width, stroke, drawn, css_class)``. Returns the text and the number of
    paths.
    """
    H, W = shape
    colour = "#" + "".join(f"{int(round(c * 255)):02x}" for c in ink)
    parts = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{H}" viewBox="0 0 {W} {H}">',
    ]
    n_paths = 0
    per_piece = max(2, int(round(piece_px / SAMPLE_PX)))
    for xy, width, stroke, drawn, cls in groups:
        parts.append(f'<g class="{cls}" fill="none" stroke="{colour}" stroke-linecap="round" stroke-linejoin="round">')
        if len(xy):
            # runs of drawn samples within a stroke
            brk = np.r_[True, (stroke[1:] != stroke[:-1]) | (drawn[1:] != drawn[:-1])]
            run = np.cumsum(brk) - 1
            first = np.flatnonzero(brk)
            n_run = np.diff(np.r_[first, len(xy)])
            for r0, nr in zip(first, n_run, strict=True):
                if not drawn[r0] or nr < 2:
                    continue
                for a in range(r0, r0 + nr - 1, per_piece):
                    b = min(a + per_piece, r0 + nr - 1)
                    idx = np.r_[np.arange(a, b, 2), b]  # every second sample (1 px) and the piece's end
                    pts = " ".join(f"{px:.2f},{py:.2f}" for px, py in xy[idx])
                    w = float(np.mean(width[a : b + 1]))
                    parts.append(f'<path stroke-width="{w:.2f}" d="M{pts.replace(" ", " L", 1)}"/>')
                    n_paths += 1
            del run
        parts.append("</g>")
    parts.append("</svg>")
    return "\n".join(parts) + "\n", n_paths
