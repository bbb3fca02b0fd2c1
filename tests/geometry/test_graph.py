"""incidence_csr against a plain dict-of-lists built in the test."""

import numpy as np

from drawover.geometry.graph import incidence_csr


def test_incidence_matches_a_plain_adjacency_list():
    rng = np.random.default_rng(4)
    n = 30
    ea = rng.integers(0, n, 200)
    eb = rng.integers(0, n, 200)
    off, inc = incidence_csr(n, ea, eb)
    ref = {v: [] for v in range(n)}
    for e, (a, b) in enumerate(zip(ea, eb, strict=True)):
        ref[int(a)].append(e)
        ref[int(b)].append(e)  # a self-loop is listed twice, like an edge with two ends
    assert off[0] == 0 and off[-1] == 2 * len(ea)
    for v in range(n):
        assert sorted(inc[off[v] : off[v + 1]].tolist()) == sorted(ref[v])
