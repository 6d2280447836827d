"""Gershgorin row sums of pair springs, accumulated in place (no temporaries)."""
import numpy as np
from numba import njit


@njit(cache=True)
def pair_load(i, j, k, k_min, rows, m, load):
    """load[a] += max(k_b, k_min) (1/m_a + 1/sqrt(m_i m_j)) for both ends of every
    row b (with ``rows[b]`` if ``rows`` is not empty): first every i end, then every
    j end, the order ``np.add.at`` over the two index arrays would add them."""
    use = rows.shape[0] > 0
    for b in range(i.shape[0]):
        if use and not rows[b]:
            continue
        a = i[b]
        kk = max(k[b], k_min)
        load[a] += kk * (1.0 / m[a] + 1.0 / np.sqrt(m[a] * m[j[b]]))
    for b in range(i.shape[0]):
        if use and not rows[b]:
            continue
        a = j[b]
        kk = max(k[b], k_min)
        load[a] += kk * (1.0 / m[a] + 1.0 / np.sqrt(m[i[b]] * m[a]))
