"""Forward kinematics, vectorised over frames and over the nodes of each tree level."""

from __future__ import annotations

import numpy as np

from drawover.geometry.transforms import trs_to_matrix
from drawover.rig.clip import Clip
from drawover.rig.skeleton import Skeleton


def local_transforms(clip: Clip) -> np.ndarray:
    """Local node transforms ``T_parent_node`` of every frame. ``(T, J, 4, 4)`` float64."""
    return trs_to_matrix(clip.translation, clip.rotation, clip.scale)


def global_transforms(skeleton: Skeleton, T_parent_node: np.ndarray) -> np.ndarray:
    """World transforms from local ones.

    Parameters
    ----------
    skeleton : Skeleton
    T_parent_node : (T, J, 4, 4) float
        Local transforms, e.g. from :func:`local_transforms`.

    Returns
    -------
    T_world_node : (T, J, 4, 4) float64
    """
    L = np.asarray(T_parent_node, dtype=np.float64)
    G = np.empty_like(L)
    parents = skeleton.parents
    for level in skeleton.levels:  # a handful of levels; each is one batched matmul
        p = parents[level]
        roots = p < 0
        if np.all(roots):
            G[:, level] = L[:, level]
            continue
        G[:, level[roots]] = L[:, level[roots]]
        kids = level[~roots]
        G[:, kids] = G[:, parents[kids]] @ L[:, kids]
    return G


def forward_kinematics(skeleton: Skeleton, clip: Clip) -> np.ndarray:
    """World transform ``T_world_node`` of every node at every frame of ``clip``. ``(T, J, 4, 4)``."""
    return global_transforms(skeleton, local_transforms(clip))
