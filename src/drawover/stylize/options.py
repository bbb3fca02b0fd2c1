"""The pipeline's knobs that a shot file does not carry, and their one resolver for pixel defaults.

Several knobs default to a fraction of the image diagonal (so a 1920×1080 shot gets the same look as a
640×480 one). :meth:`StylizeOptions.resolved` turns those ``None`` defaults into pixels for one image size;
every stage that reads them (the per-example solve, the editor's preview) reads the resolved values.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from drawover.stylize.correspond import CorrespondOptions
from drawover.stylize.guard import GuardOptions

__all__ = ["StylizeOptions"]


@dataclass(frozen=True)
class StylizeOptions:
    """Knobs of the pipeline that a shot file does not carry.

    Attributes
    ----------
    support_radius_px : float or None
        A visible line point farther than this from every correspondence becomes a zero-disparity
        support point of its bones' layers. None: 6 % of the image diagonal (48 px at 640x480).
    support_spacing_px : float
        Support points are thinned to about one per this many pixels of line.
    overlap_iterations : int
        Passes over the examples when their ranges overlap (each example is refitted against what the
        others show at its frame).
    finest_spacing_px : float
        Finest lattice spacing of the warp layers.
    coarsest_spacing_px : float or None
        First (coarsest) lattice spacing of every layer. None: 10 % of the image diagonal (64 px at
        640x480). A layer's own data often cover only one side of its bone (the other side hidden), so it
        starts coarse enough for its smooth part to reach across the bone's interior.
    base_spacing_px : float or None
        Finest spacing of the coarse single warp fitted before the layers
        (:func:`~drawover.stylize.layered_warp.fit_layers`, ``base_spacing``). None: 5 % of the image
        diagonal (32 px at 640x480); 0: no base, the paper's plain layers.
    correspond : CorrespondOptions
    guard : GuardOptions
        The per-part guard after each example's warp (:mod:`drawover.stylize.guard`).
    """

    support_radius_px: float | None = None
    support_spacing_px: float = 6.0
    overlap_iterations: int = 3
    finest_spacing_px: float = 4.0
    coarsest_spacing_px: float | None = None
    base_spacing_px: float | None = None
    correspond: CorrespondOptions = field(default_factory=CorrespondOptions)
    guard: GuardOptions = field(default_factory=GuardOptions)

    def resolved(self, width: int, height: int) -> StylizeOptions:
        """These options with every ``None`` pixel default replaced by its value for a ``width × height`` image."""
        diag = float(np.hypot(width, height))

        def px(value: float | None, fraction: float) -> float:
            return float(value) if value is not None else fraction * diag

        return dataclasses.replace(self, support_radius_px=px(self.support_radius_px, 0.06),
                                   coarsest_spacing_px=px(self.coarsest_spacing_px, 0.1),
                                   base_spacing_px=px(self.base_spacing_px, 0.05))  # fmt: skip
