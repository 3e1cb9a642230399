"""The fast MFEM kernels against their plain references.

* moments of the particle tensors (structured 2D meshes) = the particle-by-particle sum of eqn 58;
* the Kronecker factors of V^a A^a = the general L^T K L sums, whatever the contact order;
* grouping, segment sums, BSR element assembly, the rank screen, post=False.
"""

import numpy as np
import pytest

from grainpolar import Packing, Springs, detect_contacts
from grainpolar._grouping import group_order, segment_products
from grainpolar.boundary import PressureLoad, Support
from grainpolar.generate import random_disks
from grainpolar.mfem import structured_mesh
from grainpolar.mfem.locate import locate
from grainpolar.mfem.method import solve_mfem
from grainpolar.mfem.moments import moment_stiffness
from grainpolar.mfem.stiffness import (
    assemble_elements,
    deficient_elements,
    element_stiffness,
    element_zero_modes,
)
from grainpolar.micropolar import (
    _constitutive_tensors_general,
    constitutive_tensors,
    factors_to_tensors,
    tensor_factors,
)


@pytest.fixture(scope="module")
def random_packing():
    rng = np.random.default_rng(3)
    P = Packing(rng.uniform([0, 0], [12, 9], (900, 2)), rng.uniform(0.3, 0.6, 900), [0, 0, 12, 9])
    C = detect_contacts(P, 0.3)
    S = Springs(kn=rng.uniform(500, 1500, C.n), ks=rng.uniform(100, 600, C.n), gt=rng.uniform(10, 100, C.n))
    return P, C, S


@pytest.mark.parametrize("order", [1, 2, 3])
@pytest.mark.parametrize("rotation", [True, False])
def test_moments_equal_the_particle_sums(random_packing, order, rotation):
    P, C, S = random_packing
    mesh = structured_mesh([0, 0, 12, 9], (4, 3), order)  # rectangular elements: h_x != h_y
    cell, xi = locate(mesh, P.centres)
    A = constitutive_tensors(P, C, S) * P.particle_volumes[:, None, None]
    ref = element_stiffness(cell, mesh.element.shape(xi), mesh.physical_grad(cell, xi), A, mesh.num_cells, rotation)
    fast = moment_stiffness(cell, xi, tensor_factors(P, C, S), mesh.element, mesh.structured.spacing,
                            mesh.num_cells, rotation)
    assert np.abs(fast - ref).max() <= 1e-12 * np.abs(ref).max()


def test_tensor_factors_do_not_depend_on_the_contact_order(random_packing):
    P, C, S = random_packing
    rng = np.random.default_rng(0)
    perm = rng.permutation(C.n)
    # shuffled contacts, and i/j swapped on half of them (then branch, normal and arms flip too)
    Cs = C.subset(perm)
    swap = rng.random(C.n) < 0.5
    fields = {f: getattr(Cs, f).copy() for f in Cs.__dataclass_fields__}
    fields["i"][swap], fields["j"][swap] = Cs.j[swap], Cs.i[swap]
    for f in ("branch", "normal"):
        fields[f][swap] = -fields[f][swap]
    fields["arm_i"][swap], fields["arm_j"][swap] = Cs.arm_j[swap], Cs.arm_i[swap]
    Cx = type(C)(**fields)
    Sx = Springs(kn=S.kn[perm], ks=S.ks[perm], gt=S.gt[perm])
    ref = tensor_factors(P, C, S)
    assert np.abs(tensor_factors(P, Cx, Sx) - ref).max() <= 1e-13 * np.abs(ref).max()
    A = factors_to_tensors(ref) / (2.0 * P.particle_volumes)[:, None, None]
    general = _constitutive_tensors_general(P, C, S)
    assert np.abs(A - general).max() <= 1e-13 * np.abs(general).max()


def test_scalar_springs_equal_per_contact_arrays(random_packing):
    P, C, _ = random_packing
    a = tensor_factors(P, C, Springs(900.0, 300.0, 40.0))
    b = tensor_factors(P, C, Springs(np.full(C.n, 900.0), np.full(C.n, 300.0), np.full(C.n, 40.0)))
    assert np.array_equal(a, b)


def test_group_order_is_a_stable_grouping():
    keys = np.random.default_rng(1).integers(0, 50, 10_000)
    order, counts = group_order(keys, 60)
    assert np.array_equal(order, np.argsort(keys, kind="stable"))
    assert np.array_equal(counts, np.bincount(keys, minlength=60))


def test_segment_products_equal_scattered_sums():
    rng = np.random.default_rng(2)
    keys = rng.integers(0, 40, 3000)
    keys[keys == 7] = 8  # an empty group, and two empty ones at the end (42 groups)
    a, b = rng.normal(size=(3000, 2, 5)), rng.normal(size=(3000, 2, 4))
    ref = np.zeros((42, 5, 4))
    np.add.at(ref, keys, np.einsum("kri,krj->kij", a, b))
    out = segment_products(keys, a, b, 42)
    assert np.allclose(out, ref, rtol=0, atol=1e-12)
    assert not out[7].any() and not out[40:].any()


def test_bsr_element_assembly_equals_coo_sums():
    mesh = structured_mesh([0, 0, 3, 2], (3, 2), 2)
    E, nen = mesh.cells.shape
    rng = np.random.default_rng(4)
    Ce = rng.normal(size=(E, nen * 3, nen * 3))
    K, _ = assemble_elements(mesh.cells, Ce, mesh.num_nodes, 3)
    dofs = (mesh.cells[:, :, None] * 3 + np.arange(3)).reshape(E, -1)
    ref = np.zeros((mesh.num_nodes * 3,) * 2)
    np.add.at(ref, (dofs[:, :, None], dofs[:, None, :]), Ce)
    assert K.format == "bsr" and K.blocksize == (3, 3) and K.has_sorted_indices
    assert np.allclose(K.toarray(), ref, rtol=0, atol=1e-13)


def test_rank_screen_agrees_with_the_eigenvalues(random_packing):
    P, C, S = random_packing
    mesh = structured_mesh([0, 0, 12, 9], (12, 9), 3)  # about 8 particles an element: many deficient
    cell, xi = locate(mesh, P.centres)
    keep = np.bincount(cell, minlength=mesh.num_cells) > 0
    Ce = moment_stiffness(cell, xi, tensor_factors(P, C, S), mesh.element, mesh.structured.spacing, mesh.num_cells)
    zero = element_zero_modes(Ce)
    bad, nz = deficient_elements(Ce, mesh.nodes[mesh.cells[0]], rotation=True)
    assert 0 < bad.size < keep.sum()
    assert np.array_equal(bad, np.flatnonzero(zero > 3))
    assert np.array_equal(nz, zero[bad])


def test_post_false_gives_the_same_movements():
    P = random_disks(600, (0, 0, 10, 10), seed=1)
    C = detect_contacts(P, 0.05)
    sup = [Support({"ux": 0.0, "uy": 0.0}, side="bottom"), Support({"ux": 0.0}, side="left")]
    ld = [PressureLoad("top", 10.0, 0.0, 3.0)]
    mesh = structured_mesh(P.extent, (2, 2), 2)
    full = solve_mfem(P, C, Springs(1000.0, 400.0, 50.0), mesh, sup, ld)
    lean = solve_mfem(P, C, Springs(1000.0, 400.0, 50.0), mesh, sup, ld, post=False)
    assert np.array_equal(full.movements, lean.movements)
    assert lean.energy == pytest.approx(full.energy, rel=1e-12)
    assert lean.forces is None and lean.stresses is None and "post" not in lean.timings
