"""Stage 5, propagation (paper §3.6): attach the example's offsets to the skin as bind-space vectors.

With ``S_j(t) = sum_i w_ji M_i(t)`` the blended skinning transform of vertex j, the paper carries the
offset along as ``M(t, v_j) = S_j(t) S_j(te)^-1 M(te, v_j)``; for a vector only the linear part ``A_j``
counts, so ``M(t, v_j) = A_j(t) d_j`` with the bind-space offset ``d_j = A_j(te)^-1 M(te, v_j)``. Linear
blend skinning of ``v_hat_j + alpha(t) d_j`` then shows exactly ``v_j(t) + alpha(t) M(t, v_j)``: each
example is one morph target, applied before skinning, which glTF viewers play as is.
"""

from __future__ import annotations

import numpy as np

from drawover.rig.character import SkinnedMesh
from drawover.rig.skinning import blended_matrices, skinning_matrices


def bind_space_offsets(mesh: SkinnedMesh, T_world_node_te: np.ndarray, offsets_world: np.ndarray) -> np.ndarray:
    """Bind-space offsets ``d_j = A_j(te)^-1 M_j``.

    Parameters
    ----------
    mesh : SkinnedMesh
    T_world_node_te : (J, 4, 4) float
        Node world transforms at the example frame (of the edited clip).
    offsets_world : (V, 3) float
        World offsets ``M(te, v_j)`` at the example frame.

    Returns
    -------
    (V, 3) float64
        Offsets in each vertex's bind (mesh attribute) space: a morph target.
    """
    A = blended_matrices(mesh, skinning_matrices(mesh, np.asarray(T_world_node_te)[None]))[0, :, :, :3]
    return np.linalg.solve(A, np.asarray(offsets_world, dtype=np.float64)[..., None])[..., 0]
