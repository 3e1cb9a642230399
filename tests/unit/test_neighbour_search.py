"""Neighbour searches bounded by the true pairs (issue 11, items 4 and 6).

The reference is brute force (every pair's distance, small N); the memory bounds
are tracemalloc peaks (numpy's arrays are traced), which a search within twice
the largest radius around every particle exceeds by orders of magnitude.
"""

from __future__ import annotations

import tracemalloc
import warnings

import numpy as np
import pytest

import grainpolar._memory as memory
from grainpolar.cli import main
from grainpolar.contacts import ContactWarning, contacts_from_pairs, detect_contacts
from grainpolar.errors import InputFileError, ParameterError, ResourceError
from grainpolar.io import OverlapWarning, check_overlaps, read_packing, write_packing
from grainpolar.neighbours import close_pairs, coincident_pair
from grainpolar.packing import Packing

MB = 1024.0 * 1024.0


def _grid(n: int, dim: int = 2, seed: int = 0, spacing: float = 1.0) -> Packing:
    """n^dim disks/spheres of radius ~0.5 on a jittered grid (each touches its axis neighbours)."""
    rng = np.random.default_rng(seed)
    g = np.stack(np.meshgrid(*[np.arange(n)] * dim, indexing="ij"), -1).reshape(-1, dim) * spacing
    x = g + 0.5 + 1e-3 * (rng.random(g.shape) - 0.5)
    return Packing(x, 0.5 * spacing * (1.0 - 0.002 * rng.random(g.shape[0])))


def _with_huge(p: Packing, row: int, radius: float) -> Packing:
    r = p.radii.copy()
    r[row] = radius
    return Packing(p.centres, r)


class _Brute:
    """Every pair's squared distance and radii sum (the independent reference, small N)."""

    def __init__(self, x, r):
        assert len(r) < 5000
        self.n = len(r)
        self.i, self.j = np.triu_indices(self.n, 1)
        self.d2 = ((x[self.i] - x[self.j]) ** 2).sum(1)
        self.rs = r[self.i] + r[self.j]

    def keys(self, scale):
        """Sorted keys i n + j (i < j) of the pairs with |x_i - x_j| <= scale (r_i + r_j)."""
        ok = self.d2 <= (self.rs * scale) ** 2
        return self.i[ok] * self.n + self.j[ok]


def _found(x, r, scale, **kw):
    """Sorted keys i n + j (i < j) that close_pairs finds, each pair once, with their d2 checked."""
    i, j, d2 = close_pairs(x, r, scale, **kw)
    np.testing.assert_allclose(d2, ((x[i] - x[j]) ** 2).sum(1), rtol=1e-15)
    keys = np.sort(np.minimum(i, j) * len(r) + np.maximum(i, j))
    assert np.all(i != j) and np.all(np.diff(keys) > 0)  # each pair once
    return keys


def _peak(fn, *args, **kw):
    """(result or exception, tracemalloc peak in MiB) of fn(*args)."""
    tracemalloc.start()
    try:
        out = fn(*args, **kw)
    except Exception as exc:  # noqa: BLE001 - returned for the test to check
        out = exc
    peak = tracemalloc.get_traced_memory()[1] / MB
    tracemalloc.stop()
    return out, peak


# ------------------------------------------------------------ exact pairs
@pytest.mark.parametrize("dim", [2, 3])
def test_one_huge_particle_gives_exactly_the_brute_force_pairs(dim):
    p = _grid(35 if dim == 2 else 11, dim, seed=dim)
    p = _with_huge(p, p.n // 2, 15.0 if dim == 2 else 5.0)  # 30 (10) times the others
    brute = _Brute(p.centres, p.radii)
    for scale in (1.0, 1.01, 1.3):
        stats = {}
        assert np.array_equal(_found(p.centres, p.radii, scale, stats=stats), brute.keys(scale))
        assert stats["classes"] == 2 and stats["searches"] == 3
        assert stats["estimate"] == pytest.approx(stats["candidates"], rel=0.05)  # sampled estimate


@pytest.mark.parametrize("dim", [2, 3])
def test_broad_radii_give_exactly_the_brute_force_pairs(dim):
    """Radii over three decades (ten size classes), centres random: overlaps, gaps, nested particles."""
    rng = np.random.default_rng(10 + dim)
    n = 1500
    x = rng.uniform(0.0, 10.0, (n, dim))
    r = 10.0 ** rng.uniform(-3.0, 0.0, n)
    stats = {}
    assert np.array_equal(_found(x, r, 1.05, stats=stats), _Brute(x, r).keys(1.05))
    assert stats["classes"] == 10


def test_detect_contacts_equals_brute_force_contacts_with_a_huge_disk():
    p = _with_huge(_grid(40), 820, 20.0)
    c = detect_contacts(p, 0.01)
    ref = _Brute(p.centres, p.radii).keys(1.01)
    assert c.n == len(ref) > 4000
    expected = contacts_from_pairs(p, ref // p.n, ref % p.n)
    for f in c.__dataclass_fields__:
        assert np.array_equal(getattr(c, f), getattr(expected, f)), f
    assert np.all(np.diff(c.i * p.n + c.j) > 0)  # sorted by pair key, as before


# ----------------------------------------------------------- bounded cost
def test_one_huge_disk_examines_and_stores_few_pairs():
    """3,600 disks and one 100 times larger: the pairs examined are a few times the true ones.

    A search within twice the largest radius examines all 6.5e6 pairs (104 MiB of pair rows)."""
    p = _with_huge(_grid(60), 1830, 50.0)
    stats = {}
    true = _found(p.centres, p.radii, 1.01, stats=stats).size
    assert stats["candidates"] <= 3 * true
    c, peak = _peak(detect_contacts, p, 0.01)
    assert c.n == true and peak < 8.0


def test_reader_with_one_huge_disk_is_bounded_and_reports_every_overlap(tmp_path):
    """1,600 disks, one 60 times larger: every pair was within twice the largest radius (80 MiB)."""
    p = _with_huge(_grid(40), 820, 30.0)
    path = tmp_path / "huge.csv"
    write_packing(path, p)
    with pytest.warns(OverlapWarning, match=r"(id 820 and id \d+|id \d+ and id 820) .*overlap by .* pair\(s\) above it"):
        q, peak = _peak(read_packing, path)
    assert isinstance(q, Packing) and peak < 8.0
    x, r = p.centres, p.radii
    i, j = np.triu_indices(p.n, 1)
    rel = (r[i] + r[j] - np.sqrt(((x[i] - x[j]) ** 2).sum(1))) / (2 * np.minimum(r[i], r[j]))
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        worst, a, b = check_overlaps(q)
    k = int(np.argmax(rel))
    assert worst == pytest.approx(rel[k]) and (a, b) == (i[k], j[k])
    assert f"; {np.count_nonzero(rel > 0.05)} pair(s) above it)" in str(w[0].message)


def test_overlap_report_names_the_first_pair_among_equal_overlaps():
    x = np.array([[0.0, 0.0], [1.75, 0.0], [3.5, 0.0], [5.25, 0.0]])
    p = Packing(x[::-1].copy(), np.ones(4))  # rows 3,2,1,0 from the left; three equal overlaps (exact)
    with pytest.warns(OverlapWarning, match=r"id 0 and id 1 overlap by 0.25 = 12.5% .*; 3 pair\(s\) above it\)"):
        assert check_overlaps(p)[1:] == (0, 1)


# ------------------------------------------------------ coincident centres
def test_coincident_pair_against_brute_force():
    rng = np.random.default_rng(7)
    for trial in range(20):
        n = int(rng.integers(2, 60))
        x = rng.integers(0, 4, (n, 2)).astype(float)  # many repeats, ties in x alone too
        if trial % 3 == 0:
            x[:, 1] += 0.5 * np.arange(n)  # first coordinates tie, centres all differ
        eq = np.all(x[:, None] == x[None], axis=-1) & np.tri(n, k=-1, dtype=bool)  # eq[b, a]: a < b
        later = np.flatnonzero(eq.any(axis=1))
        expected = None if later.size == 0 else (int(np.argmax(eq[later[0]])), int(later[0]))
        assert coincident_pair(x) == expected


def test_coincident_points_fail_by_sorting_not_by_pairs(tmp_path):
    """5,000 disks at one centre: 1.25e7 coincident pairs (200 MiB) were listed before the error."""
    n = 5000
    path = tmp_path / "same.csv"
    path.write_text("id,x,y,r\n5,0,0,1\n" + "".join(f"{k},2.5,1,0.5\n" for k in range(10, 10 + n)))
    exc, peak = _peak(read_packing, path)
    assert isinstance(exc, InputFileError) and peak < 20.0
    assert "duplicated particle: ids 10 and 11 (lines 3 and 4) have the same centre [2.5, 1.0]" in str(exc)
    assert exc.line == 4
    p = Packing(np.full((n, 3), 0.25), np.full(n, 0.5))
    exc, peak = _peak(detect_contacts, p, 0.01)
    assert isinstance(exc, ParameterError) and peak < 20.0
    assert str(exc) == "particles 0 and 1 have coincident centres"


# --------------------------------------------------- memory and plausibility
def test_too_many_pairs_fail_before_allocating(monkeypatch):
    p = _grid(40)  # 1,600 disks: at tolerance 100 all 1.28e6 pairs are contacts, about 300 MiB
    monkeypatch.setattr(memory, "available_memory", lambda: 64 * MB)
    exc, peak = _peak(detect_contacts, p, 100.0)
    assert isinstance(exc, ResourceError) and isinstance(exc, MemoryError) and peak < 2.0
    msg = str(exc)
    assert msg.startswith("contact detection at tolerance 100 on 1600 particles would examine about 1.28e+06 "
                          "particle pairs (1.6e+03 per particle): needs about ")
    assert "times the 64 MiB available; lower the contact tolerance" in msg
    assert detect_contacts(p, 0.01).n == 2 * 40 * 39  # a normal tolerance still fits


def test_memory_estimate_covers_the_measured_peak(monkeypatch):
    """The estimate is an upper bound of the traced peak, within a factor 3 of it."""
    p = _grid(20)  # 400 disks, every pair a contact at tolerance 100
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ContactWarning)
        c, peak = _peak(detect_contacts, p, 100.0)
    assert c.n == 400 * 399 // 2
    monkeypatch.setattr(memory, "available_memory", lambda: 0.0)
    with pytest.raises(ResourceError) as info:
        detect_contacts(p, 100.0)
    assert peak * MB <= info.value.needed <= 3 * peak * MB


def test_reader_fails_cleanly_when_nearly_every_pair_overlaps(tmp_path, monkeypatch):
    monkeypatch.setattr(memory, "available_memory", lambda: 32 * MB)
    rng = np.random.default_rng(1)
    p = Packing(rng.random((3000, 2)) * 1e-3, np.ones(3000))
    path = tmp_path / "blob.csv"
    write_packing(path, p)
    with pytest.raises(ResourceError, match=r"blob\.csv: overlap check of 3000 particles would examine about "
                       r"4\.5e\+06 particle pairs .*most particles overlap each other"):
        read_packing(path)


@pytest.mark.parametrize(("dim", "n", "tol", "z"), [(2, 20, 1.5, 17.9), (3, 10, 0.8, 21)])
def test_implausible_coordination_warns_with_the_coordination(dim, n, tol, z):
    p = _grid(n, dim)
    with pytest.warns(ContactWarning, match=rf"contact tolerance {tol:g} gives a mean coordination of {z:g} "
                      r"contacts per particle \(\d+ contacts, \d+ (disks|spheres)\), more than (12|20)"):
        c = detect_contacts(p, tol)
    assert 2 * c.n / p.n == pytest.approx(z, abs=0.05)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        detect_contacts(p, 0.01)  # 4 (2D) or 6 (3D) contacts per particle: quiet


def test_cli_prints_one_line_for_the_warning_and_the_memory_error(tmp_path, monkeypatch, capsys):
    path = tmp_path / "grid.csv"
    write_packing(path, _grid(20))
    assert main(["info", str(path), "--tol", "1.5"]) == 0
    err = capsys.readouterr().err.splitlines()
    assert [ln for ln in err if "coordination of 17.9" in ln] == [
        next(ln for ln in err if ln.startswith("grainpolar: warning: contact tolerance 1.5"))
    ]
    monkeypatch.setattr(memory, "available_memory", lambda: 16 * MB)
    assert main(["info", str(path), "--tol", "100"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("grainpolar: error: contact detection at tolerance 100 on 400 ")
