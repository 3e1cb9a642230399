"""The particles' split among MPI ranks, checked without MPI: curve order, ghost layers, counting."""

import numpy as np
import pytest

from grainpolar.contacts import detect_contacts
from grainpolar.errors import ParameterError
from grainpolar.generate import random_disks, random_spheres
from grainpolar.parallel.dem import local_contacts
from grainpolar.parallel.mpi import RankError, agree, launched_rank, launched_size
from grainpolar.parallel.partition import morton_keys, partition


def test_morton_keys_visit_the_quadrants_in_z_order():
    # the four quadrants of a square: (0,0), (1,0), (0,1), (1,1) in Z order
    pts = np.array([[0.9, 0.9], [0.1, 0.9], [0.9, 0.1], [0.1, 0.1]])
    assert np.argsort(morton_keys(pts)).tolist() == [3, 2, 1, 0]
    pts3 = np.array([[x, y, z] for z in (0.1, 0.9) for y in (0.1, 0.9) for x in (0.1, 0.9)])
    assert np.argsort(morton_keys(pts3[::-1])).tolist() == list(range(8))[::-1]


def test_partition_gives_every_particle_to_one_rank_in_equal_runs():
    pk = random_disks(500, (0, 0, 30, 30), seed=2)
    part = partition(pk.centres, 3)
    owned = [part.owned(r) for r in range(3)]
    assert sorted(np.concatenate(owned).tolist()) == list(range(pk.n))
    assert [o.size for o in owned] == [167, 166, 167]
    for r in range(3):
        assert (part.owner(owned[r]) == r).all()


@pytest.mark.parametrize(("make", "parts"), [(lambda: random_disks(800, (0, 0, 60, 20), seed=5), 3),
                                             (lambda: random_spheres(600, (0, 0, 0, 16, 8, 8), seed=5), 4)])
def test_ghost_layers_find_every_contact_once(make, parts):
    """The ranks' own contacts, found among own and ghost particles, are the packing's contacts, each once."""
    pk = make()
    ref = detect_contacts(pk, 0.03)
    got = [local_contacts(pk, 0.03, r, parts) for r in range(parts)]
    i = np.concatenate([g.pairs(r)[0] for r, g in enumerate(got)])
    j = np.concatenate([g.pairs(r)[1] for r, g in enumerate(got)])
    order = np.lexsort((j, i))
    np.testing.assert_array_equal(i[order], ref.i)
    np.testing.assert_array_equal(j[order], ref.j)
    # each rank sees all the contacts of its own particles (its rows of the stiffness are complete)
    for r, g in enumerate(got):
        counts = np.bincount(g.contacts.i, minlength=g.rows.size) + np.bincount(g.contacts.j, minlength=g.rows.size)
        np.testing.assert_array_equal(counts[g.own_start:g.own_start + g.n_own], ref.counts(pk.n)[g.own])
        assert (g.partition.owner(g.own) == r).all()
        assert np.all(np.diff(g.partition.position[g.rows]) > 0)  # curve order: the matrix columns increase
        assert 0 < g.rows.size - g.n_own < g.n_own  # a ghost layer, not the whole packing


def test_launch_size_and_rank_come_from_the_launcher(monkeypatch):
    for name in ("OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "MV2_COMM_WORLD_SIZE", "OMPI_COMM_WORLD_RANK", "PMI_RANK",
                 "MV2_COMM_WORLD_RANK"):
        monkeypatch.delenv(name, raising=False)
    assert (launched_size(), launched_rank()) == (1, 0)
    monkeypatch.setenv("PMI_SIZE", "4")
    monkeypatch.setenv("PMI_RANK", "3")
    assert (launched_size(), launched_rank()) == (4, 3)


class _Ranks:
    """A communicator stand-in: this rank's error status and the others'."""

    def __init__(self, others):
        self.others = others

    def allgather(self, mine):
        return [mine, *self.others]


def test_agree_raises_another_ranks_error_on_every_rank():
    assert agree(_Ranks([None]), lambda: 7) == 7
    with pytest.raises(RankError, match="rank 1: bad spring"):
        agree(_Ranks(["bad spring"]), lambda: 7)

    def fail():
        raise ParameterError("mine")

    with pytest.raises(ParameterError, match="mine"):
        agree(_Ranks([None]), fail)
