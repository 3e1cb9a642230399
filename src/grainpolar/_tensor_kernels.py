"""Compiled sum of the 2D tensor factors by particle (:func:`grainpolar.micropolar.tensor_factors`).

numpy's chunked ``bincount`` took 0.65 s at 1e6 disks (18 sums per incidence
over 6e6 incidences); one pass over the contacts, adding each contact's 18
products to both of its particles, takes a tenth of that.  Imported only
where used (numba).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def factor_sums(i, j, normal, branch, arm_i, arm_j, kn, ks, gt, out):
    """``out[a] += Q_q l_l`` of every contact of particle a (see ``micropolar.tensor_factors``).

    ``kn, ks, gt`` have one value or one per contact; ``out`` is (N, 18),
    column ``q * 3 + l``.  From ``i`` the neighbour's contact vector is
    ``arm_j``, from ``j`` it is ``arm_i``.
    """
    per_n, per_s, per_g = kn.size > 1, ks.size > 1, gt.size > 1
    for c in range(i.size):
        k_n = kn[c] if per_n else kn[0]
        k_s = ks[c] if per_s else ks[0]
        g_t = gt[c] if per_g else gt[0]
        n1, n2 = normal[c, 0], normal[c, 1]
        k11 = k_n * n1 * n1 + k_s * n2 * n2
        k12 = (k_n - k_s) * n1 * n2
        k22 = k_n * n2 * n2 + k_s * n1 * n1
        l1, l2 = branch[c, 0], branch[c, 1]
        ll0, ll1, ll2 = l1 * l1, l1 * l2, l2 * l2
        for side in range(2):
            a = i[c] if side == 0 else j[c]
            r1 = arm_j[c, 0] if side == 0 else arm_i[c, 0]
            r2 = arm_j[c, 1] if side == 0 else arm_i[c, 1]
            qa = k12 * r1 - k11 * r2
            qb = k22 * r1 - k12 * r2
            q22 = r1 * qb - r2 * qa + g_t
            w = (k11, k12, k22, qa, qb, q22)
            for q in range(6):
                out[a, 3 * q] += w[q] * ll0
                out[a, 3 * q + 1] += w[q] * ll1
                out[a, 3 * q + 2] += w[q] * ll2
