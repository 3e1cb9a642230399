"""Contact detection and contact geometry, checked against brute force and hand formulas.

Every expected value here is computed independently of :mod:`grainpolar.contacts`:
an O(N^2) double loop for detection, and the definitions of the theory notes
(``x_c = x_i + (r_i + g/2) n``, ``r^c = r - l``) for the geometry.
"""

from __future__ import annotations

import numpy as np
import pytest

from grainpolar.contacts import contact_frames, contacts_from_pairs, detect_contacts
from grainpolar.errors import ParameterError
from grainpolar.packing import Packing


def _random_packing(n, dim, seed, box=10.0, rmin=0.3, rmax=0.7):
    rng = np.random.default_rng(seed)
    x = rng.uniform(0.0, box, size=(n, dim))
    r = rng.uniform(rmin, rmax, size=n)
    return Packing(x, r)


def _brute_force_pairs(packing, tol):
    """All pairs i < j with |x_j - x_i| <= (r_i + r_j)(1 + tol), in lexicographic order."""
    x, r = packing.centres, packing.radii
    out = []
    for i in range(packing.n):
        for j in range(i + 1, packing.n):
            if np.linalg.norm(x[j] - x[i]) <= (r[i] + r[j]) * (1.0 + tol):
                out.append((i, j))
    return np.array(out, dtype=np.int64).reshape(-1, 2)


# ----------------------------------------------------------------- detection
@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("tol", [0.0, 0.01, 0.1, 0.5])
def test_detection_matches_brute_force(dim, tol):
    box = 10.0 if dim == 2 else 5.0
    pk = _random_packing(300, dim, seed=100 + dim, box=box)
    c = detect_contacts(pk, tol=tol)
    want = _brute_force_pairs(pk, tol)
    assert want.shape[0] > 0
    got = np.stack([c.i, c.j], axis=1)
    np.testing.assert_array_equal(got, want)
    assert np.all(c.i < c.j)
    key = c.i * pk.n + c.j
    assert np.all(np.diff(key) > 0)  # sorted, no duplicates


def test_detection_with_unequal_radii_far_apart_pairs():
    """One large particle among small ones: the KD-tree radius must cover the large pairs."""
    x = np.array([[0.0, 0.0], [5.2, 0.0], [0.0, 5.0], [10.0, 10.0], [10.39, 10.0]])
    r = np.array([5.0, 0.25, 0.1, 0.2, 0.2])
    pk = Packing(x, r)
    c = detect_contacts(pk, tol=0.0)
    np.testing.assert_array_equal(np.stack([c.i, c.j], 1), [[0, 1], [0, 2], [3, 4]])


def test_detection_small_inputs_and_bad_tolerance():
    pk1 = Packing(np.zeros((1, 2)), np.ones(1))
    assert detect_contacts(pk1).n == 0
    pk2 = Packing(np.array([[0.0, 0.0], [5.0, 0.0]]), np.ones(2))
    c = detect_contacts(pk2, tol=0.01)
    assert c.n == 0 and c.branch.shape == (0, 2)
    for bad in (-0.1, np.nan, np.inf):
        with pytest.raises(ParameterError):
            detect_contacts(pk2, tol=bad)


# -------------------------------------------------------- contacts_from_pairs
def test_contacts_from_pairs_merges_and_orders():
    pk = _random_packing(8, 2, seed=3)
    i = [5, 1, 3, 1, 2, 7, 5]
    j = [1, 5, 0, 5, 6, 0, 1]
    c = contacts_from_pairs(pk, i, j)
    np.testing.assert_array_equal(c.i, [0, 0, 1, 2])
    np.testing.assert_array_equal(c.j, [3, 7, 5, 6])


@pytest.mark.parametrize(
    ("i", "j"),
    [([0, 2], [1, 2]), ([0], [8]), ([-1], [3]), ([9], [0])],
)
def test_contacts_from_pairs_rejects_self_and_out_of_range(i, j):
    pk = _random_packing(8, 2, seed=4)
    with pytest.raises(ParameterError):
        contacts_from_pairs(pk, i, j)


def test_contacts_from_pairs_rejects_coincident_centres_and_bad_shapes():
    pk = Packing(np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 0.0]]), np.ones(3))
    with pytest.raises(ParameterError):
        contacts_from_pairs(pk, [0], [1])
    with pytest.raises(ParameterError):
        contacts_from_pairs(pk, [0, 1], [2])


def test_empty_pair_list():
    pk = _random_packing(5, 3, seed=5)
    c = contacts_from_pairs(pk, [], [])
    assert c.n == 0
    assert c.branch.shape == (0, 3) and c.tangents.shape == (0, 2, 3)


# ------------------------------------------------------------------ geometry
@pytest.mark.parametrize("dim", [2, 3])
def test_geometry_against_definitions(dim):
    """branch, gap, contact point in the middle of the gap/overlap, arms."""
    pk = _random_packing(120, dim, seed=7 + dim, box=6.0 if dim == 2 else 3.5)
    c = detect_contacts(pk, tol=0.3)
    assert c.n > 20
    assert np.any(c.gap < 0) and np.any(c.gap > 0)  # overlaps and gaps both tested
    x, r = pk.centres, pk.radii
    want = {f: [] for f in ("branch", "distance", "normal", "gap", "point", "arm_i", "arm_j")}
    for k in range(c.n):
        a, b = c.i[k], c.j[k]
        l = x[b] - x[a]
        dist = np.sqrt(np.sum(l**2))
        n = l / dist
        g = dist - r[a] - r[b]
        xc = x[a] + (r[a] + 0.5 * g) * n
        for f, v in zip(want, (l, dist, n, g, xc, xc - x[a], xc - x[b])):
            want[f].append(v)
        # the contact point is equidistant from both surfaces along the line of centres
        # (signed distances along n: deep overlaps may put x_c behind a centre)
        assert abs(np.dot(xc - x[a], n) - r[a] - 0.5 * g) <= 1e-13
        assert abs(np.dot(x[b] - xc, n) - r[b] - 0.5 * g) <= 1e-13
    for f, v in want.items():
        np.testing.assert_allclose(getattr(c, f), np.array(v), rtol=0, atol=1e-14, err_msg=f)
    np.testing.assert_allclose(c.arm_j, c.arm_i - c.branch, rtol=0, atol=1e-14)


def test_contact_point_hand_cases():
    # touching: x_c on the surfaces; gap 0.2: in the middle; overlap 0.4: in the middle
    x = np.array([[0.0, 0.0], [3.0, 0.0], [0.0, 2.0], [0.0, 4.8], [4.0, 4.0], [4.0, 5.6]])
    r = np.array([1.0, 2.0, 0.4, 2.2, 1.0, 1.0])
    pk = Packing(x, r)
    c = contacts_from_pairs(pk, [0, 2, 4], [1, 3, 5])
    np.testing.assert_allclose(c.gap, [0.0, 0.2, -0.4], atol=1e-15)
    np.testing.assert_allclose(c.point, [[1.0, 0.0], [0.0, 2.5], [4.0, 4.8]], atol=1e-15)
    np.testing.assert_allclose(c.arm_i, [[1.0, 0.0], [0.0, 0.5], [0.0, 0.8]], atol=1e-15)
    np.testing.assert_allclose(c.arm_j, [[-2.0, 0.0], [0.0, -2.3], [0.0, -0.8]], atol=1e-15)


# -------------------------------------------------------------------- frames
def test_frames_2d():
    rng = np.random.default_rng(11)
    n = rng.normal(size=(50, 2))
    n /= np.linalg.norm(n, axis=1)[:, None]
    t = contact_frames(n)
    assert t.shape == (50, 1, 2)
    np.testing.assert_allclose(t[:, 0], np.stack([-n[:, 1], n[:, 0]], 1), atol=0)


def test_frames_3d_orthonormal_right_handed():
    rng = np.random.default_rng(12)
    n = rng.normal(size=(200, 3))
    n = np.concatenate([n, np.eye(3), -np.eye(3), [[1, 1, 1]], [[0, 1e-9, 1]]])
    n /= np.linalg.norm(n, axis=1)[:, None]
    t = contact_frames(n)
    s, tt = t[:, 0], t[:, 1]
    for a, b in ((n, s), (n, tt), (s, tt)):
        np.testing.assert_allclose(np.einsum("ij,ij->i", a, b), 0, atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(s, axis=1), 1, rtol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(tt, axis=1), 1, rtol=1e-15)
    # right-handed: n x s = t
    np.testing.assert_allclose(np.cross(n, s), tt, atol=1e-15)
    np.testing.assert_allclose(np.einsum("ij,ij->i", np.cross(n, s), tt), 1, rtol=1e-14)


def test_subset_and_counts():
    pk = _random_packing(60, 2, seed=13, box=4.0)
    c = detect_contacts(pk, tol=0.2)
    counts = np.zeros(pk.n, dtype=int)
    for a, b in zip(c.i, c.j):
        counts[a] += 1
        counts[b] += 1
    np.testing.assert_array_equal(c.counts(pk.n), counts)
    keep = c.gap < 0
    s = c.subset(keep)
    np.testing.assert_array_equal(s.i, c.i[keep])
    np.testing.assert_array_equal(s.arm_j, c.arm_j[keep])
