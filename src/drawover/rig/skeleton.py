"""The skeleton: a tree of transform nodes with a rest pose."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True, eq=False)
class Skeleton:
    """A tree of nodes with rest local transforms.

    Nodes are sorted so that ``parents[i] < i`` (roots have parent ``-1``). Besides the joints of a
    character's skins, a skeleton read from glTF also holds their non-joint ancestors (such as a
    ``Z_UP`` root carrying a matrix) and the nodes of rigid meshes, so that forward kinematics alone
    gives every world transform a mesh needs.

    Attributes
    ----------
    names : tuple of str, length J
        Node names; unnamed glTF nodes are named ``node<index>``.
    parents : (J,) int64
        Parent index, ``-1`` for a root.
    rest_translation : (J, 3) float64
        Local translation in the parent's frame (metres, or the file's units).
    rest_rotation : (J, 4) float64
        Local rotation ``quat_xyzw``.
    rest_scale : (J, 3) float64
        Local scale.
    is_joint : (J,) bool
        True for nodes that a skin lists as a joint (what a user poses).
    source_index : (J,) int64
        Index of the node in the source file (glTF node index, BVH joint order), ``-1`` if none.
    """

    names: tuple[str, ...]
    parents: np.ndarray
    rest_translation: np.ndarray
    rest_rotation: np.ndarray
    rest_scale: np.ndarray
    is_joint: np.ndarray
    source_index: np.ndarray
    _levels: tuple[np.ndarray, ...] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        parents = np.asarray(self.parents, dtype=np.int64)
        n = len(self.names)
        if parents.shape != (n,):
            raise ValueError("Skeleton: parents must have one entry per name")
        if np.any(parents >= np.arange(n)):
            raise ValueError("Skeleton: nodes must be sorted so that parents[i] < i")
        depth = np.zeros(n, dtype=np.int64)
        for i in range(n):  # one pass over nodes (not vertices): depth of a sorted tree
            depth[i] = 0 if parents[i] < 0 else depth[parents[i]] + 1
        levels = tuple(np.flatnonzero(depth == d) for d in range(int(depth.max(initial=0)) + 1))
        object.__setattr__(self, "parents", parents)
        object.__setattr__(self, "_levels", levels)

    @property
    def n_nodes(self) -> int:
        """Number of nodes J (joints and helper nodes)."""
        return len(self.names)

    @property
    def levels(self) -> tuple[np.ndarray, ...]:
        """Node indices grouped by depth (roots first), for FK vectorised over each level."""
        return self._levels

    @property
    def joint_indices(self) -> np.ndarray:
        """Indices of the nodes that are skin joints. ``(Jj,) int64``."""
        return np.flatnonzero(self.is_joint)

    def index(self, name: str) -> int:
        """Index of the node called ``name``; ``KeyError`` if there is none."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(name) from None
