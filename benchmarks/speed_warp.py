"""One warp layer: our injective multilevel FFD vs pirt's injective multiscale B-spline field vs scipy's
thin-plate RBF, on the same correspondences.

Data (640x480 image, seeded): ``n`` points uniform in the image (16 px margin); targets = a smooth field
(a 14 px radial bulge + a 6 px sinusoidal sway) plus a wobble of N(0, 0.5 px) per point, as a traced
drawing has. Each method is timed fitting the points and evaluating the warp at 10,000 fixed query
points (a character's vertices); the residual is measured at the data points, and fold-overs on a grid
every ``step`` px over the whole image as triangles of the grid whose orientation flips (for ours also the
analytic Jacobian determinant at the grid nodes).

* ours: :func:`drawover.stylize.mba.fit_injective_ffd`, finest spacing 4 px (the pipeline's).
* pirt: ``DeformationFieldForward.from_points_multiscale((H, W), 4, p, q, injective=True,
  frozenedge=True)``, finest sampling 4 px; its field is dense, read at points by linear interpolation.
* scipy: ``RBFInterpolator(p, q - p, kernel="thin_plate_spline")`` (exact interpolation); at 20,000 points
  the dense solve (3.2 GB, O(n^3)) does not fit this machine's time, so that row uses ``neighbors=64``.
"""

from __future__ import annotations

import numpy as np

from benchmarks._util import Row, failure, have, side_by_side, spread
from drawover.stylize.mba import fit_injective_ffd

SECTION = "2. warp layer"
W, H = 640, 480
TARGET = ">= 10x faster than pirt at equal or lower residual, 0 fold-overs"


def make_data(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    p = rng.uniform([16, 16], [W - 16, H - 16], (n, 2))
    c = np.array([0.45 * W, 0.4 * H])
    d = p - c
    g = np.exp(-np.sum(d * d, 1) / (2 * 110.0**2))
    field = 14.0 * g[:, None] * d / 110.0
    field += np.stack([6.0 * np.sin(p[:, 1] / 70.0), 4.0 * np.cos(p[:, 0] / 90.0)], 1)
    q = p + field + rng.normal(0, 0.5, p.shape)
    query = np.random.default_rng(99).uniform([0, 0], [W, H], (10_000, 2))
    return p, q, query


def grid(step: float) -> tuple[np.ndarray, tuple[int, int]]:
    xs, ys = np.arange(0, W + 1e-9, step), np.arange(0, H + 1e-9, step)
    gx, gy = np.meshgrid(xs, ys)
    return np.stack([gx.ravel(), gy.ravel()], 1), (len(ys), len(xs))


def flipped_triangles(mapped: np.ndarray, shape: tuple[int, int]) -> int:
    """Triangles of the grid (two per cell) whose orientation flips under the map."""
    m = mapped.reshape(shape[0], shape[1], 2)
    a, b, c, d = m[:-1, :-1], m[:-1, 1:], m[1:, :-1], m[1:, 1:]

    def cross(p0, p1, p2):
        e1, e2 = p1 - p0, p2 - p0
        return e1[..., 0] * e2[..., 1] - e1[..., 1] * e2[..., 0]

    # on the identity both are positive (x right, y down)
    return int(np.count_nonzero(cross(a, b, c) <= 0) + np.count_nonzero(cross(b, d, c) <= 0))


class Ours:
    name = "ours (injective FFD)"

    def fit(self, p, q):
        return fit_injective_ffd(p, q, finest_spacing=4.0)

    def apply(self, model, x):
        return model.apply(x)


class Pirt:
    name = "pirt (injective=True)"

    def fit(self, p, q):
        import pirt

        return pirt.DeformationFieldForward.from_points_multiscale(
            (H, W), 4, p.copy(), q.copy(), injective=True, frozenedge=True
        )

    def apply(self, model, x):
        inside = np.clip(x, 0, [W - 1.001, H - 1.001])  # its field covers the pixel grid only
        return x + np.stack([model.get_field_in_points(inside, 1), model.get_field_in_points(inside, 0)], 1)


class RBF:
    def __init__(self, neighbors: int | None):
        self.neighbors = neighbors
        self.name = "scipy RBF thin-plate" + (f" (neighbors={neighbors})" if neighbors else " (exact)")

    def fit(self, p, q):
        from scipy.interpolate import RBFInterpolator

        return p, RBFInterpolator(p, q - p, kernel="thin_plate_spline", neighbors=self.neighbors)

    def apply(self, model, x):
        return x + model[1](x)


def _measure(method, p, q, query, step: float) -> dict:
    model = method.fit(p, q)
    res = np.linalg.norm(method.apply(model, p) - q, axis=1)
    g, shape = grid(step)
    out = {
        "residual_mean": float(res.mean()),
        "residual_max": float(res.max()),
        "flipped": flipped_triangles(method.apply(model, g), shape),
    }
    if isinstance(method, Ours):
        det = model.jacobian_det(g)
        out["det_negative"] = int(np.count_nonzero(det <= 0))
        out["det_min"] = float(det.min())
    return out


def run(quick: bool) -> list[Row]:
    sizes = (100, 400, 1000) if quick else (200, 2_000, 20_000)
    repeats = 3 if quick else 7
    step = 4.0 if quick else 2.0
    have_pirt = have("pirt")
    rows: list[Row] = []
    ours = Ours()
    for n in sizes:
        p, q, query = make_data(n)
        peers = [Pirt() if have_pirt else None, RBF(64 if n > 5000 else None)]
        o_q = _measure(ours, p, q, query, step)
        for peer in peers:
            pname = peer.name if peer is not None else "pirt (injective=True)"
            row = Row(
                section=SECTION,
                name=f"{n:,} correspondences vs {pname}",
                unit="ms",
                peer_name=pname,
                target=TARGET if isinstance(peer, Pirt) or peer is None else "",
            )
            fo = lambda p=p, q=q, query=query: ours.apply(ours.fit(p, q), query)  # noqa: E731
            if peer is None:
                a, _, _ = side_by_side(fo, None, repeats)
                row.value, row.value_spread, row.n = float(np.median(a)), spread(a), repeats
                row.status = "not installed: pirt"
                row.extra = {"ours": o_q}
                row.notes = _quality_note(o_q, None)
                rows.append(row)
                continue
            try:
                p_q = _measure(peer, p, q, query, step)
                fp = lambda peer=peer, p=p, q=q, query=query: peer.apply(peer.fit(p, q), query)  # noqa: E731
                a, b, r = side_by_side(fo, fp, repeats)
            except Exception as exc:  # noqa: BLE001 - a peer that cannot run is reported
                a, _, _ = side_by_side(fo, None, repeats)
                row.value, row.value_spread, row.n = float(np.median(a)), spread(a), repeats
                row.status = f"failed: {failure(exc)}"
                row.extra = {"ours": o_q}
                rows.append(row)
                continue
            row.value, row.value_spread, row.n = float(np.median(a)), spread(a), repeats
            row.peer, row.peer_spread = float(np.median(b)), spread(b)
            row.ratio, row.ratio_spread = float(np.median(r)), spread(r)
            row.extra = {"ours": o_q, "peer": p_q, "grid_step_px": step}
            row.notes = _quality_note(o_q, p_q)
            if isinstance(peer, Pirt):
                row.met = bool(
                    row.ratio <= 0.1 and o_q["residual_mean"] <= p_q["residual_mean"] + 1e-9 and o_q["flipped"] == 0
                )
            rows.append(row)
    return rows


def _quality_note(o: dict, p: dict | None) -> str:
    s = (
        f"residual mean/max ours {o['residual_mean']:.2f}/{o['residual_max']:.2f} px, "
        f"fold-overs ours {o['flipped']} grid triangles ({o['det_negative']} det<=0)"
    )
    if p is not None:
        s += f"; peer residual {p['residual_mean']:.2f}/{p['residual_max']:.2f} px, fold-overs {p['flipped']}"
    return s
