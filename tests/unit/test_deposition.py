"""Gravity-deposited disks (``generate.deposited_disks``), checked with independent geometry.

Contacts are found here with :class:`scipy.spatial.cKDTree`, not with the
library's neighbour search.  The rows of a deposited packing are in deposition
order, so the supports of disk ``i`` are its contacts with rows ``< i``, the
walls and the floor.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from grainpolar.errors import ParameterError
from grainpolar.generate import RadiusDistribution, deposited_disks, deposited_spheres

TOUCH = 1e-9  # relative gap of a contact
WIDTH = 40.0


@pytest.fixture(scope="module")
def deposit():
    return deposited_disks(2000, WIDTH, seed=3)


def _pairs(packing):
    """Pairs (P, 2) within 2 r_max and their relative gaps |x_j - x_i| / (r_i + r_j) - 1."""
    x, r = packing.centres, packing.radii
    pairs = cKDTree(x).query_pairs(2.0 * r.max() * (1.0 + TOUCH), output_type="ndarray")
    gap = np.linalg.norm(x[pairs[:, 1]] - x[pairs[:, 0]], axis=1) / r[pairs].sum(axis=1) - 1.0
    return pairs, gap


def _supports(packing):
    """Every support of every disk: (disk, normal (S, 2) from the support to the disk, contact x)."""
    x, r = packing.centres, packing.radii
    pairs, gap = _pairs(packing)
    pairs = np.sort(pairs[gap <= TOUCH], axis=1)
    upper, lower = pairs[:, 1], pairs[:, 0]  # the later disk rests on the earlier one
    nrm = x[upper] - x[lower]
    nrm /= np.linalg.norm(nrm, axis=1)[:, None]
    left = np.flatnonzero(x[:, 0] - r <= TOUCH * r)
    right = np.flatnonzero(x[:, 0] + r >= WIDTH - TOUCH * r)
    disk = np.concatenate([upper, left, right])
    normal = np.concatenate([nrm, np.tile([1.0, 0.0], (left.size, 1)), np.tile([-1.0, 0.0], (right.size, 1))])
    xc = x[disk, 0] - r[disk] * normal[:, 0]
    return disk, normal, xc


def test_no_overlaps(deposit):
    _, gap = _pairs(deposit)
    assert gap.min() > -1e-12
    x, r = deposit.centres, deposit.radii
    assert np.all(x[:, 0] - r > -1e-12) and np.all(x[:, 0] + r < WIDTH + 1e-12) and np.all(x[:, 1] - r > -1e-12)
    assert np.isclose(deposit.box[3], np.max(x[:, 1] + r)) and np.array_equal(deposit.box[:3], [0.0, 0.0, WIDTH])


def test_every_disk_rests_on_earlier_disks_walls_or_floor(deposit):
    n = deposit.n
    x, r = deposit.centres, deposit.radii
    on_floor = x[:, 1] - r <= TOUCH * r
    disk, normal, xc = _supports(deposit)
    count = np.bincount(disk, minlength=n)
    assert np.all(count[~on_floor] >= 2)
    # the centre horizontally between the contact points of its supports
    lo = np.full(n, np.inf)
    hi = np.full(n, -np.inf)
    np.minimum.at(lo, disk, xc)
    np.maximum.at(hi, disk, xc)
    assert np.all(((lo < x[:, 0]) & (x[:, 0] < hi))[~on_floor])
    # gravity in the cone of the support normals: a normal pointing right (angle
    # theta_a <= pi/2) and one pointing left (theta_b >= pi/2) less than pi apart
    theta = np.arctan2(normal[:, 1], normal[:, 0])
    theta = np.where(theta < -0.5 * np.pi, theta + 2.0 * np.pi, theta)  # in [-pi/2, 3pi/2)
    a = np.full(n, -np.inf)
    b = np.full(n, np.inf)
    np.maximum.at(a, disk[normal[:, 0] >= 0.0], theta[normal[:, 0] >= 0.0])
    np.minimum.at(b, disk[normal[:, 0] <= 0.0], theta[normal[:, 0] <= 0.0])
    assert np.all((b - a < np.pi)[~on_floor])
    # most disks rest on two supports at or below their centre; the others are wedged
    # under a neighbour's flank (contact above the centre, stable without friction)
    below = normal[:, 1] >= -TOUCH
    n_below = np.bincount(disk[below], minlength=n)
    share = np.mean((n_below >= 2)[~on_floor])
    assert 0.9 < share < 1.0


def test_solid_fraction_and_coordination(deposit):
    # measured for seeds 0-9: 0.76-0.78 (box up to the highest disk)
    assert 0.75 < deposit.solid_fraction < 0.79
    _, gap = _pairs(deposit)
    z = 2.0 * np.count_nonzero(gap <= TOUCH) / deposit.n
    assert 3.6 < z < 4.0  # two supports each, counted from both sides, less the floor's


def test_more_trials_pack_denser():
    loose = deposited_disks(400, 20.0, seed=5, trials=1)
    dense = deposited_disks(400, 20.0, seed=5, trials=8)
    assert dense.solid_fraction > loose.solid_fraction + 0.01


def test_reproducible_with_a_seed():
    a = deposited_disks(300, 15.0, RadiusDistribution.bidisperse(0.4, 0.6), seed=11)
    b = deposited_disks(300, 15.0, RadiusDistribution.bidisperse(0.4, 0.6), seed=11)
    c = deposited_disks(300, 15.0, RadiusDistribution.bidisperse(0.4, 0.6), seed=12)
    assert np.array_equal(a.centres, b.centres) and np.array_equal(a.radii, b.radii)
    assert not np.array_equal(a.centres, c.centres)


def test_equal_disks_and_progress():
    calls = []
    p = deposited_disks(500, 10.5, 0.5, seed=2, progress=lambda *a: calls.append(a))
    _, gap = _pairs(p)
    assert gap.min() > -1e-12 and np.all(p.radii == 0.5)
    assert calls[-1] == ("deposition: 500 disks", 500, 500) and len(calls) == 100


@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        ({"n": 0, "width": 10.0}, "n: expected an integer >= 1, got 0"),
        ({"n": 10, "width": -1.0}, "width: expected a finite number > 0, got -1.0"),
        ({"n": 10, "width": 1.0}, "width: expected more than the largest diameter 2 r_max = 1.2, got 1"),
        ({"n": 10, "width": 10.0, "trials": 0}, "trials: expected an integer >= 1, got 0"),
        ({"n": 10, "width": 10.0, "radii": [0.5, 0.5]}, "radii: expected 10 radii, got 2"),
        ({"n": 10, "width": 10.0, "seed": "x"}, "seed: cannot make a random generator"),
    ],
)
def test_bad_parameters(kwargs, words):
    with pytest.raises(ParameterError) as err:
        deposited_disks(**kwargs)
    assert words in str(err.value) and "\n" not in str(err.value)


def test_cli_pack_deposited_disks(tmp_path, capsys):
    from grainpolar import cli
    from grainpolar.io import read_packing

    out = tmp_path / "dep.csv"
    argv = ["pack", "deposited-disks", "--n", "150", "--width", "8", "--seed", "4", "--trials", "2", "--out", str(out)]
    assert cli.main(argv) == 0
    p = read_packing(out)
    q = deposited_disks(150, 8.0, seed=4, trials=2)
    assert np.allclose(p.centres, q.centres, rtol=0, atol=1e-12) and np.allclose(p.radii, q.radii, rtol=0, atol=1e-12)
    capsys.readouterr()
    assert cli.main(["pack", "deposited-disks", "--n", "10", "--out", str(out)]) == 2
    assert "pack deposited-disks: needs --n (the particle count) and --width" in capsys.readouterr().err
    assert cli.main(["pack", "deposited-disks", "--n", "10", "--width", "5", "--box", "0", "0", "1", "1", "--out", str(out)]) == 2
    assert "option(s) --box do not apply" in capsys.readouterr().err
    argv = ["pack", "deposited-spheres", "--n", "40", "--width", "4", "--depth", "3", "--seed", "1", "--out", str(out)]
    assert cli.main(argv) == 0
    p = read_packing(out)
    assert p.dim == 3 and np.allclose(p.centres, deposited_spheres(40, 4.0, seed=1, depth=3.0).centres, rtol=0, atol=1e-12)


# ================================================================== spheres
SIDE = 5.0


@pytest.fixture(scope="module")
def sphere_deposit():
    return deposited_spheres(300, SIDE, seed=0)


def test_spheres_do_not_overlap_and_stay_in_the_box(sphere_deposit):
    p = sphere_deposit
    x, r = p.centres, p.radii
    _, gap = _pairs(p)
    assert gap.min() > -1e-12
    for axis in (0, 2):
        assert np.all(x[:, axis] - r > -1e-12) and np.all(x[:, axis] + r < SIDE + 1e-12)
    assert np.all(x[:, 1] - r > -1e-12)
    assert np.allclose(p.box, [0.0, 0.0, 0.0, SIDE, np.max(x[:, 1] + r), SIDE])


def test_every_sphere_is_held_by_earlier_spheres_walls_or_floor(sphere_deposit):
    """Gravity in the cone of the normals of its contacts with rows before it (and walls): nnls residual 0."""
    from scipy.optimize import nnls

    p = sphere_deposit
    x, r = p.centres, p.radii
    pairs, gap = _pairs(p)
    pairs = np.sort(pairs[gap <= TOUCH], axis=1)
    walls = [(0, 0.0, 1.0), (0, SIDE, -1.0), (2, 0.0, 1.0), (2, SIDE, -1.0)]
    three = 0
    for i in np.flatnonzero(x[:, 1] - r > TOUCH * r):
        below = pairs[pairs[:, 1] == i, 0]
        normals = [(x[i] - x[j]) / np.linalg.norm(x[i] - x[j]) for j in below]
        for axis, at, sign in walls:
            if abs(x[i, axis] - at) - r[i] <= TOUCH * r[i]:
                normals.append(sign * np.eye(3)[axis])
        assert len(normals) >= 2, i
        _, residual = nnls(np.array(normals).T, np.array([0.0, 1.0, 0.0]))
        assert residual < 1e-9, i
        three += len(normals) >= 3
    assert three > 0.9 * np.count_nonzero(x[:, 1] - r > TOUCH * r)  # most rest on three


def test_spheres_solid_fraction_seed_and_errors(sphere_deposit):
    # measured for seeds 0-4: 0.455-0.478 (300 spheres in 5 x 5 fill about 2.5 layers; box up to the top)
    assert 0.44 < sphere_deposit.solid_fraction < 0.49
    a = deposited_spheres(60, 4.0, 0.5, seed=7, depth=5.0)
    b = deposited_spheres(60, 4.0, 0.5, seed=7, depth=5.0)
    assert np.array_equal(a.centres, b.centres) and a.box[5] == 5.0
    with pytest.raises(ParameterError, match=r"^depth: expected more than the largest diameter 2 r_max = 1.2, got 1$"):
        deposited_spheres(10, 4.0, depth=1.0)
    with pytest.raises(ParameterError, match=r"^trials: expected an integer >= 1, got 0$"):
        deposited_spheres(10, 4.0, trials=0)


def test_cli_pack_options_of_another_kind_are_a_clear_error(tmp_path, capsys):
    """--width on a random kind (whose generator takes **kwargs) used to end in a TypeError's text."""
    from grainpolar import cli

    out = tmp_path / "p.csv"
    assert cli.main(["pack", "random-disks", "--n", "10", "--box", "0", "0", "5", "5", "--width", "3",
                     "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "pack random-disks: option(s) --width do not apply to this kind" in err and "TypeError" not in err
    assert "unexpected keyword" not in err and not out.exists()
    assert cli.main(["pack", "deposited-disks", "--n", "10", "--width", "5", "--init", "hex", "--out", str(out)]) == 2
    assert "option(s) --init do not apply" in capsys.readouterr().err
