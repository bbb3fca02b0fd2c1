"""Honest acceptance of a pose fit, part by part: which drawn strokes no line explains, which parts moved off the ink.

A global residual hides a limb. A fit that leaves a drawn arm with no line on it (the arm folded inside the torso)
or swings a part far from where it was with no ink under its lines (a leg pushed into a gap) can still have a small
mean distance from lines to ink. So the fitted pose's full-size measure (:class:`~.pose_objective.Measure`) is split:

- **Unexplained strokes.** Ink centre-line pixels farther than ``explain_px`` from every visible line of the fitted
  pose *and* outside the fitted character's coverage (grown by ``outside_px``) are drawn shapes the pose does not
  show. Hatching and interior strokes lie inside the figure and do not count. They are grouped into connected
  strokes (8-connected after a dilation by ``join_px``, so a drawing's own small gaps do not split a stroke); a group
  with at least ``min_stroke_px`` of centre line (default 4 % of the image diagonal, 32 px at 640×480) is a flag,
  named by the part whose visible line is nearest to it and placed by its bounding box. A stroke that comes within
  ``attach_px`` (default 3 % of the diagonal) of ink on or inside the figure is a drawn shape the pose does not
  show (*unexplained*: an arm the fit left folded away; a drawing's gaps often fall where a limb meets the body);
  one that does not is *stray* ink (a note, a stray line off the figure), reported but not held against the fit.
- **Unsupported parts.** Per part (the skin bone that weighs most on a line point's mesh vertices), the mean
  distance from its visible line points to the ink. A part whose lines are on average farther than ``unsupported_px``
  from any ink while the fit moved it at least ``moved_px`` in the image is a flag: the fit put it there with
  nothing drawn under it.

Each flag names the part (a joint name), its image region (``x0, y0, x1, y1`` pixels) and the distances that made
it one; :func:`~.pose_fit.fit_pose` reports them, and a flagged fit never calls itself fitted.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["PartFlag", "part_flags", "part_residuals", "point_parts"]


@dataclass(frozen=True)
class PartFlag:
    """One part of a pose fit that the drawing does not support.

    Attributes
    ----------
    kind : {"unexplained", "stray", "unsupported"}
        ``"unexplained"``: drawn ink outside the fitted figure, touching it, that no line of the fitted pose explains;
        ``"stray"``: such ink that does not come near the figure;
        ``"unsupported"``: a part the fit moved whose lines have no ink under them.
    part : str
        The joint (skin bone) nearest the stroke, or the part moved.
    region_px : (x0, y0, x1, y1)
        Image region (pixels) of the stroke or of the part's lines.
    distance_px : float
        Mean distance of the stroke from the fitted lines, or of the part's lines from the ink.
    length_px : float
        Centre-line length of the stroke (pixels), or the part's image motion (pixels).
    """

    kind: str
    part: str
    region_px: tuple[float, float, float, float]
    distance_px: float
    length_px: float

    def describe(self) -> str:
        x0, y0, x1, y1 = (int(round(v)) for v in self.region_px)
        if self.kind == "stray":
            return (f"a stray stroke (x {x0}-{x1}, y {y0}-{y1}, {self.length_px:.0f} px long) away from the figure "
                    "was left out")  # fmt: skip
        if self.kind == "unexplained":
            return (f"a drawn stroke near {self.part} (x {x0}-{x1}, y {y0}-{y1}, {self.length_px:.0f} px long) is "
                    f"{self.distance_px:.0f} px from every line of the fitted pose")  # fmt: skip
        return (f"{self.part} (x {x0}-{x1}, y {y0}-{y1}) was moved {self.length_px:.0f} px with no ink under its "
                f"lines ({self.distance_px:.1f} px from the ink)")  # fmt: skip

    def as_dict(self) -> dict:
        return {"kind": self.kind, "part": self.part, "region_px": [round(float(v), 1) for v in self.region_px],
                "distance_px": round(float(self.distance_px), 2), "length_px": round(float(self.length_px), 1),
                "message": self.describe()}  # fmt: skip


def point_parts(mesh, vertex: np.ndarray, bary: np.ndarray) -> np.ndarray:
    """The part (skeleton node) of mesh points: the bone with the largest skin weight on the point.

    ``vertex (N, 3) int, bary (N, 3) float -> (N,) int`` node indices.
    """
    n = len(vertex)
    if n == 0:
        return np.zeros(0, np.int64)
    K = mesh.bone_index.shape[1]
    bones = mesh.bone_index[vertex].reshape(n, 3 * K)
    wts = (mesh.bone_weight[vertex] * bary[:, :, None]).reshape(n, 3 * K)
    # sum the weight per bone over the three vertices: compare each slot with every other slot
    same = bones[:, :, None] == bones[:, None, :]
    total = np.einsum("nab,nb->na", same, wts)
    return mesh.bone_node[bones[np.arange(n), np.argmax(total, axis=1)]]


def part_residuals(parts: np.ndarray, line_to_ink: np.ndarray, n_nodes: int) -> tuple[np.ndarray, np.ndarray]:
    """Mean line → ink distance and line-point count per node. ``-> (n_nodes,) float (nan: no points), int``."""
    count = np.bincount(parts, minlength=n_nodes)
    total = np.bincount(parts, weights=line_to_ink, minlength=n_nodes)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / np.maximum(count, 1), np.nan), count


def part_flags(
    names, mesh, measure, skeleton: np.ndarray, coverage: np.ndarray, moved_px: np.ndarray | None, *,
    explain_px: float, outside_px: float = 4.0, join_px: float = 6.0, min_stroke_px: float = 32.0,
    attach_px: float = 24.0,
    unsupported_px: float = 8.0, min_moved_px: float = 10.0, min_points: int = 10,
) -> list[PartFlag]:  # fmt: skip
    """The flags of the module notes for a fitted pose.

    Parameters
    ----------
    names : sequence of str
        Skeleton node names.
    mesh : SkinnedMesh
    measure : Measure
        The fitted pose's full-size measure (its line points and their distances to the ink).
    skeleton : (H, W) bool
        The ink's centre line.
    coverage : (H, W) bool
        Where the fitted character covers the image.
    moved_px : (n_nodes,) float, optional
        Per part, how far (pixels, mean) the fit moved its points in the image from the unedited pose; None: no
        "unsupported" flags.
    explain_px, outside_px, join_px, min_stroke_px, attach_px, unsupported_px, min_moved_px : float
        Thresholds of the module notes (pixels).
    min_points : int
        Least line points a part needs to be judged unsupported.

    Returns
    -------
    list of PartFlag
        Largest strokes first, then parts.
    """
    from scipy.ndimage import binary_dilation, distance_transform_edt, label
    from scipy.spatial import cKDTree

    ln = measure.lines
    parts = point_parts(mesh, ln.vertex, ln.bary)
    flags: list[PartFlag] = []
    H, W = coverage.shape
    grown = binary_dilation(coverage, iterations=max(1, int(round(outside_px))))
    r, c = np.nonzero(skeleton & ~grown)
    if len(r) and len(ln.xy):
        tree = cKDTree(ln.xy)
        dist, _ = tree.query(np.stack([c + 0.5, r + 0.5], axis=1))
        off = dist > explain_px
        ij, dist = np.stack([r, c], axis=1)[off], dist[off]
        ink_xy = ij[:, ::-1] + 0.5
        img = np.zeros((H, W), bool)
        img[ij[:, 0], ij[:, 1]] = True
        lab, n = label(binary_dilation(img, iterations=max(1, int(round(join_px / 2)))), structure=np.ones((3, 3)))
        group = lab[ij[:, 0], ij[:, 1]]
        size = np.bincount(group, minlength=n + 1)  # centre-line pixels: about the stroke's length
        # which strokes hang on the figure: within attach_px of ink on or inside it
        attached = distance_transform_edt(~(skeleton & grown))[ij[:, 0], ij[:, 1]] <= attach_px
        for g in np.argsort(-size):  # strokes, not points
            if g == 0 or size[g] < min_stroke_px:
                continue
            p = ink_xy[group == g]
            _, near = tree.query(p.mean(axis=0))
            kind = "unexplained" if attached[group == g].any() else "stray"
            flags.append(PartFlag(kind, names[int(parts[near])], (*p.min(0), *p.max(0)),
                                  float(dist[group == g].mean()), float(size[g])))  # fmt: skip
    if moved_px is not None and len(parts):
        res, count = part_residuals(parts, measure.line_to_ink, len(names))
        bad = np.flatnonzero((count >= min_points) & (res > unsupported_px) & (moved_px >= min_moved_px))
        for j in bad[np.argsort(-res[bad])]:
            p = ln.xy[parts == j]
            flags.append(PartFlag("unsupported", names[int(j)], (*p.min(0), *p.max(0)), float(res[j]),
                                  float(moved_px[j])))  # fmt: skip
    return flags
