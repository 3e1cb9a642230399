"""The surface envelope's membrane filter, decided on a grid, against its definition by all pairs."""

import numpy as np
import pytest

from grainpolar.boundary import _membrane_keep
from grainpolar.generate import fcc_lattice, random_disks, random_spheres, simple_cubic_lattice


def _definition(t, r, top):
    """Keep k when no particle whose projection overlaps k's (|t_j - t_k| <= r_j + r_k) tops it by 2 r_k."""
    diff = t[None, :, :] - t[:, None, :]
    overlap = np.einsum("kjm,kjm->kj", diff, diff) <= (r[:, None] + r[None, :]) ** 2
    local = np.where(overlap, top[None, :], -np.inf).max(axis=1)
    return top >= local - 2.0 * r


def _projection(p, axis=1):
    tang = [a for a in range(p.dim) if a != axis]
    return p.centres[:, tang], p.radii, p.centres[:, axis] + p.radii


@pytest.mark.parametrize(
    "make",
    [
        lambda: simple_cubic_lattice(12, 10, 12, 0.5),  # columns project onto one point, exactly
        lambda: fcc_lattice(6, 5, 6, 0.5),
        lambda: random_spheres(1500, (0, 0, 0, 12, 12, 12), seed=4),
        lambda: random_disks(1500, (0, 0, 40, 40), seed=4),
    ],
    ids=["cubic", "fcc", "random spheres", "random disks"],
)
def test_grid_decisions_equal_the_pairs(make):
    t, r, top = _projection(make())
    got = _membrane_keep(t, r, top)
    want = _definition(t, r, top)
    np.testing.assert_array_equal(got, want)
    assert 0 < got.sum() < got.size  # some particles are on the envelope, some under it


def test_one_large_particle_and_scattered_points_fall_back_to_the_pairs():
    rng = np.random.default_rng(1)
    t = rng.random((400, 2)) * 30.0
    r = np.full(400, 0.5)
    r[7] = 9.0  # reach of 19 cells: the grid would scan too far
    top = rng.random(400) * 5.0 + r
    np.testing.assert_array_equal(_membrane_keep(t, r, top), _definition(t, r, top))


def test_particles_the_bounds_leave_open_are_decided_by_their_pairs(monkeypatch):
    """Scattered particles at random heights: a high particle within reach but not overlapping leaves the
    bounds apart, and those particles go to the pairs."""
    import grainpolar.boundary as boundary

    rng = np.random.default_rng(2)
    t = rng.random((3000, 2)) * 40.0
    r = rng.uniform(0.4, 0.6, 3000)
    top = rng.random(3000) * 6.0 + r
    seen = []
    pairs = boundary._membrane_keep_pairs
    monkeypatch.setattr(boundary, "_membrane_keep_pairs", lambda t, r, top, rows: seen.append(rows.size) or pairs(t, r, top, rows))
    np.testing.assert_array_equal(_membrane_keep(t, r, top), _definition(t, r, top))
    assert seen and 0 < seen[0] < 3000
