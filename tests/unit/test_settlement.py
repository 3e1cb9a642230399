"""The settlement is read under the load, at the loaded surface, whatever touches the walls.

The paper reads it on the centre line under the load.  A particle that
reaches the wall below the surface (seen only through a sliver of the
wall's gap) carries no load and must not be the one read; nor may a shift
of the interval's start by 1e-6 switch the particle.
"""

import numpy as np
import pytest

from grainpolar.boundary import PressureLoad
from grainpolar.case import settlement
from grainpolar.generate import random_disks
from grainpolar.packing import Packing


def _wall_packing():
    """A row of surface disks (r = 0.25) on a base, the first 1.4e-7 off the wall x = 0, and
    below it a disk (r = 0.23) whose top is 0.9 below the surface poking 1e-6 past the wall."""
    r = 0.25
    xs = 1.4e-7 + r + 2 * r * np.arange(8)
    surface = np.column_stack([xs, np.full(8, 3.0)])
    base = np.column_stack([xs, np.full(8, 3.0 - 2 * r - 1.0)])
    buried = [[0.23 - 1e-6, 3.0 + r - 0.9 - 0.23]]
    centres = np.concatenate([buried, surface, base])
    radii = np.r_[0.23, np.full(16, r)]
    return Packing(centres, radii, [0.0, 0.0, 4.0, 3.0 + r])


def _depth_marker(packing):
    """Movements whose settlement names the row: u_y = -row."""
    u = np.zeros((packing.n, 3))
    u[:, 1] = -np.arange(packing.n)
    return u


def test_a_buried_wall_particle_is_not_read():
    p = _wall_packing()
    load = PressureLoad("top", 75.0, 0.0, 1.33)
    st = settlement(None, p, _depth_marker(p), [load])
    assert st.row == 1  # the surface disk at the wall, not the buried disk 0 that covers x = 0
    assert st.value == pytest.approx(1.0)
    rows, f = load.forces(p)
    assert 0 not in rows  # the buried disk carries none of the pressure


def test_a_shift_of_the_start_by_1e_6_reads_the_same_particle():
    p = _wall_packing()
    u = _depth_marker(p)
    a = settlement(None, p, u, [PressureLoad("top", 75.0, 0.0, 1.33)])
    b = settlement(None, p, u, [PressureLoad("top", 75.0, 1e-6, 1.33)])
    assert a.row == b.row and a.value == b.value


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_generated_packings_read_the_settlement_at_the_surface(seed):
    """On generated packings the read particle lies at the loaded surface: its top is within
    its own diameter of the highest top near the start, and from +- 1e-6 reads the same one."""
    p = random_disks(276, (0.0, 0.0, 7.0, 8.1), seed=seed)
    u = _depth_marker(p)
    st = settlement(None, p, u, [PressureLoad("top", 75.0, 0.0, 1.33)])
    top = p.centres[:, 1] + p.radii
    near = np.abs(p.centres[:, 0]) <= 2 * p.radii.max()
    assert top[near].max() - top[st.row] <= 2 * p.radii[st.row]
    shifted = settlement(None, p, u, [PressureLoad("top", 75.0, 1e-6, 1.33)])
    assert shifted.row == st.row


def test_load_weighted_settlement_is_work_conjugate():
    """sum f.u / sum |f| under a uniform settlement is that settlement, whatever the shares."""
    p = _wall_packing()
    u = np.zeros((p.n, 3))
    u[:, 1] = -0.01
    u[:, 0] = 0.3  # horizontal movement does no work against a vertical pressure
    st = settlement(None, p, u, [PressureLoad("top", 75.0, 0.2, 2.9)])
    assert st.weighted == pytest.approx(0.01, rel=1e-12)


# ------------------------------------------ the envelope's cost is set by the particles forming it
def _peak_mib(fn):
    import tracemalloc

    tracemalloc.start()
    try:
        out = fn()
        return out, tracemalloc.get_traced_memory()[1] / 2**20
    finally:
        tracemalloc.stop()


def test_one_tiny_rattler_does_not_set_the_envelope_sampling():
    from grainpolar.boundary import surface_envelope

    p = random_disks(300, (0.0, 0.0, 8.0, 6.0), seed=4)
    tiny = Packing(np.r_[p.centres, [[4.0, 3.0]]], np.r_[p.radii, 1e-7], p.box)  # a rattler inside
    (rows, length), peak = _peak_mib(lambda: surface_envelope(tiny, "top"))
    ref_rows, ref_length = surface_envelope(p, "top")
    assert peak < 64
    np.testing.assert_array_equal(rows, ref_rows)
    np.testing.assert_allclose(length, ref_length, rtol=0, atol=1e-12)


def test_one_small_sphere_on_a_3d_surface_bounds_the_sampling():
    from grainpolar.boundary import surface_envelope
    from grainpolar.generate import simple_cubic_lattice

    p = simple_cubic_lattice(10, 4, 10, radius=0.5)
    top = p.centres[:, 1].max() + 0.5
    small = Packing(np.r_[p.centres, [[2.0, top + 0.01, 2.0]]], np.r_[p.radii, 0.01], p.box)
    (rows, area), peak = _peak_mib(lambda: surface_envelope(small, "top"))
    assert peak < 256
    assert area.sum() == pytest.approx(10.0 * 10.0, rel=1e-12)
    assert p.n in rows  # the small sphere on top still takes its share


def test_one_huge_disk_among_the_surface():
    from grainpolar.boundary import surface_envelope

    p = random_disks(400, (0.0, 0.0, 20.0, 5.0), seed=2)
    big = Packing(np.r_[p.centres, [[10.0, 5.0 + 3.0]]], np.r_[p.radii, 3.0],
                  [p.box[0], p.box[1], p.box[2], 5.0 + 6.0])
    (rows, length), peak = _peak_mib(lambda: surface_envelope(big, "top"))
    assert peak < 64 and length.sum() == pytest.approx(20.0, rel=1e-12)
    k = np.flatnonzero(rows == p.n)[0]
    # its own diameter, and the membrane's bridges to the surface beside it (at most a particle each)
    assert 6.0 <= length[k] <= 6.0 + 4 * p.radii.max()
