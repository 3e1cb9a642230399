"""Packing structure statistics against closed forms on lattices and hand-made packings."""

from __future__ import annotations

import math

import numpy as np
import pytest

from grainpolar.contacts import contacts_from_pairs, detect_contacts
from grainpolar.errors import ParameterError
from grainpolar.generate import fcc_lattice, hexagonal_lattice, square_lattice
from grainpolar.packing import Packing
from grainpolar.structure import (
    crystallinity,
    gap_quantiles,
    mean_coordination,
    packing_structure,
    psi6,
    relative_gaps,
)

TOUCH = 1e-9  # lattice neighbours touch to round-off


def _rotated(packing: Packing, angle: float) -> Packing:
    c, s = math.cos(angle), math.sin(angle)
    return Packing(packing.centres @ np.array([[c, s], [-s, c]]), packing.radii)


# ===================================================================== psi6
def test_psi6_of_a_hexagonal_lattice_is_one_for_every_disk():
    p = hexagonal_lattice(7, 6, radius=0.5)
    value = psi6(p, detect_contacts(p, TOUCH))
    # Bonds at multiples of 60 degrees from the x axis: exp(6 i theta) = 1,
    # at the edges (2 to 5 neighbours) as inside.
    np.testing.assert_allclose(value, 1.0, atol=1e-12)
    assert crystallinity(p, detect_contacts(p, TOUCH)) == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize("angle", [0.1, 0.4, -1.3])
def test_psi6_phase_is_six_times_the_lattice_orientation(angle):
    p = _rotated(hexagonal_lattice(6, 6), angle)
    np.testing.assert_allclose(psi6(p, detect_contacts(p, TOUCH)), np.exp(6j * angle), atol=1e-12)
    # The 6 nearest neighbours of an interior disk are its hexagonal shell.
    inner = np.all(np.abs(p.centres - p.centres.mean(axis=0)) < 1.5, axis=1)
    np.testing.assert_allclose(psi6(p, k=6)[inner], np.exp(6j * angle), atol=1e-12)


def test_psi6_of_a_square_lattice():
    k = 6
    p = square_lattice(k, k, radius=0.5)
    value = psi6(p, detect_contacts(p, TOUCH))
    i, j = np.rint(p.centres.T - 0.5).astype(int)
    edge = (i == 0) | (i == k - 1) | (j == 0) | (j == k - 1)
    corner = ((i == 0) | (i == k - 1)) & ((j == 0) | (j == k - 1))
    # Interior: bonds at 0, 90, 180, 270 degrees, exp(6 i theta) = 1, -1, 1, -1: psi6 = 0.
    np.testing.assert_allclose(value[~edge], 0.0, atol=1e-12)
    # Edge: three bonds 90 degrees apart (1 - 1 + 1) / 3 in its own frame, modulus 1/3.
    np.testing.assert_allclose(np.abs(value[edge & ~corner]), 1.0 / 3.0, atol=1e-12)
    # Corner: two bonds at right angles, (1 - 1) / 2 = 0.
    np.testing.assert_allclose(value[corner], 0.0, atol=1e-12)
    # So the mean modulus is 4 (k - 2) (1/3) / k^2.
    expected = 4 * (k - 2) / (3 * k * k)
    assert crystallinity(p, detect_contacts(p, TOUCH)) == pytest.approx(expected, abs=1e-12)
    # Four nearest neighbours of an interior disk: psi6 = 0 again.
    np.testing.assert_allclose(psi6(p, k=4)[~edge], 0.0, atol=1e-12)


def test_psi6_of_bonds_thirty_degrees_apart_and_of_a_lone_disk():
    # Disk 0 has neighbours at 0 and 30 degrees: (1 + exp(i pi)) / 2 = 0.
    # Disk 3 is far from everything: no neighbours, NaN, left out of the mean.
    centres = [[0.0, 0.0], [2.0, 0.0], [2.0 * math.cos(math.pi / 6), 2.0 * math.sin(math.pi / 6)], [10.0, 10.0]]
    p = Packing(np.array(centres), np.ones(4))
    c = contacts_from_pairs(p, np.array([0, 0]), np.array([1, 2]))
    value = psi6(p, c)
    assert abs(value[0]) < 1e-12
    # Disks 1 and 2 have one bond each: |psi6| = 1, phases 0 and 6 (pi + pi/6) = pi.
    np.testing.assert_allclose(value[1:3], [1.0, -1.0], atol=1e-12)
    assert np.isnan(value[3])
    assert crystallinity(p, c) == pytest.approx(2.0 / 3.0, abs=1e-12)


def test_psi6_bad_arguments():
    p = hexagonal_lattice(3, 2)
    c = detect_contacts(p, TOUCH)
    with pytest.raises(ParameterError, match="not both or neither"):
        psi6(p)
    with pytest.raises(ParameterError, match="not both or neither"):
        psi6(p, c, k=6)
    with pytest.raises(ParameterError, match="k: expected an integer >= 1"):
        psi6(p, k=0)
    with pytest.raises(ParameterError, match="more than 6 particles"):
        psi6(p, k=6)
    q = fcc_lattice(1, 1, 1)
    with pytest.raises(ParameterError, match="disks \\(2D\\), this packing is 3D"):
        psi6(q, detect_contacts(q, TOUCH))


# ============================================================ coordination
def test_mean_coordination_of_a_hexagonal_lattice():
    nx, ny = 7, 6
    p = hexagonal_lattice(nx, ny)
    c = detect_contacts(p, TOUCH)
    # Bonds: nx - 1 in each of ny rows, 2 nx - 1 between each pair of rows.
    bonds = ny * (nx - 1) + (ny - 1) * (2 * nx - 1)
    assert c.n == bonds
    assert mean_coordination(p, c) == pytest.approx(2.0 * bonds / (nx * ny), rel=1e-15)
    # One far-away disk more: a rattler, counted only in the plain mean.
    q = Packing(np.vstack([p.centres, [100.0, 100.0]]), np.append(p.radii, 0.5))
    cq = detect_contacts(q, TOUCH)
    assert mean_coordination(q, cq) == pytest.approx(2.0 * bonds / (nx * ny + 1), rel=1e-15)
    assert mean_coordination(q, cq, without_rattlers=True) == pytest.approx(2.0 * bonds / (nx * ny), rel=1e-15)


# ===================================================================== gaps
def test_relative_gaps_and_their_quantiles():
    # A row of disks of radius 1 and 0.5 alternately, with chosen relative gaps.
    wanted = np.array([0.0, 0.01, -0.002, 0.04, 0.02])
    radii = np.array([1.0, 0.5, 1.0, 0.5, 1.0, 0.5])
    sums = radii[:-1] + radii[1:]
    x = np.concatenate([[0.0], np.cumsum(sums * (1.0 + wanted))])
    p = Packing(np.column_stack([x, np.zeros_like(x)]), radii)
    c = detect_contacts(p, 0.05)
    assert c.n == 5
    order = np.argsort(c.i)
    np.testing.assert_allclose(relative_gaps(p, c)[order], wanted, atol=1e-14)
    q = gap_quantiles(p, c, (0.0, 0.5, 1.0))
    np.testing.assert_allclose(q, [-0.002, 0.01, 0.04], atol=1e-14)
    # Contacts found at a tolerance have relative gaps up to it, not above.
    c2 = detect_contacts(p, 0.015)
    assert c2.n == 3 and relative_gaps(p, c2).max() <= 0.015
    with pytest.raises(ParameterError, match="quantile levels"):
        gap_quantiles(p, c, (0.5, 2.0))
    empty = Packing(np.array([[0.0, 0.0], [5.0, 0.0]]), np.ones(2))
    assert np.all(np.isnan(gap_quantiles(empty, detect_contacts(empty, 0.05))))


def test_packing_structure_collects_the_statistics():
    p = hexagonal_lattice(7, 6)
    s = packing_structure(p, 0.01)
    assert s["n_particles"] == 42 and s["n_contacts"] == 6 * 6 + 5 * 13
    assert s["coordination"] == pytest.approx(2.0 * 101 / 42)
    assert s["rattlers"] == 0 and s["crystallinity"] == pytest.approx(1.0)
    assert s["mean_radius"] == pytest.approx(0.5)
    assert set(s["gap_quantiles"]) == {0.0, 0.05, 0.25, 0.5, 0.75, 0.95, 1.0}
    assert max(abs(v) for v in s["gap_quantiles"].values()) < 1e-12
    s3 = packing_structure(fcc_lattice(2, 2, 2), 0.01)
    assert s3["crystallinity"] is None and s3["n_contacts"] > 0
