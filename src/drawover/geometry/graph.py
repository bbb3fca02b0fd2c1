"""Small graph helpers shared by the line code (chains of segments through shared nodes)."""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True)
def incidence_csr(n_nodes: int, ea: np.ndarray, eb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover
    """Edges incident to each node of an undirected graph, in CSR form.

    Parameters
    ----------
    n_nodes : int
    ea, eb : (E,) int64
        End nodes of each edge (``0 <= ea, eb < n_nodes``).

    Returns
    -------
    offsets : (n_nodes + 1,) int64
        Node ``v``'s incident edges are ``incident[offsets[v]:offsets[v + 1]]`` (its degree is the length).
    incident : (2 E,) int64
        Edge indices, in edge order within each node.
    """
    E = ea.shape[0]
    offsets = np.zeros(n_nodes + 1, np.int64)
    for e in range(E):
        offsets[ea[e] + 1] += 1
        offsets[eb[e] + 1] += 1
    for v in range(n_nodes):
        offsets[v + 1] += offsets[v]
    fill = offsets[:-1].copy()
    incident = np.empty(2 * E, np.int64)
    for e in range(E):
        incident[fill[ea[e]]] = e
        fill[ea[e]] += 1
        incident[fill[eb[e]]] = e
        fill[eb[e]] += 1
    return offsets, incident
