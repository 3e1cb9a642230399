"""The 2D closed-form constitutive tensors equal the general L^T K L sums."""

import numpy as np

from grainpolar import Packing, Springs, detect_contacts
from grainpolar.micropolar import _constitutive_tensors_2d, _constitutive_tensors_general


def test_2d_closed_form_equals_general_path_with_per_contact_springs():
    rng = np.random.default_rng(0)
    P = Packing(rng.uniform(0, 10, (400, 2)), rng.uniform(0.3, 0.6, 400), [0, 0, 10, 10])
    C = detect_contacts(P, 0.3)
    S = Springs(kn=rng.uniform(500, 1500, C.n), ks=rng.uniform(100, 600, C.n), gt=rng.uniform(10, 100, C.n))
    fast = _constitutive_tensors_2d(P, C, S)
    slow = _constitutive_tensors_general(P, C, S)
    assert np.abs(fast - slow).max() <= 1e-13 * np.abs(slow).max()


def test_2d_assembly_tensor_equals_the_particle_average():
    """The assembly tensor from the summed factors is (1/V) sum_a V^a A^a of the general path."""
    from grainpolar import micropolar

    rng = np.random.default_rng(1)
    P = Packing(rng.uniform(0, 10, (400, 2)), rng.uniform(0.3, 0.6, 400), [0, 0, 10, 10])
    C = detect_contacts(P, 0.3)
    S = Springs(kn=rng.uniform(500, 1500, C.n), ks=400.0, gt=rng.uniform(10, 100, C.n))
    A = micropolar.assembly_tensor(P, C, S)
    slow = np.einsum("a,aij->ij", P.particle_volumes, _constitutive_tensors_general(P, C, S)) / P.volume
    assert np.abs(A - slow).max() <= 1e-13 * np.abs(slow).max()
    assert np.abs(A - A.T).max() <= 1e-14 * np.abs(A).max()


def test_tensor_factors_the_same_with_scalar_and_per_contact_springs():
    """The compiled sum reads a spring constant once or per contact: both give the same factors."""
    from grainpolar.micropolar import tensor_factors

    rng = np.random.default_rng(2)
    P = Packing(rng.uniform(0, 10, (300, 2)), rng.uniform(0.3, 0.6, 300), [0, 0, 10, 10])
    C = detect_contacts(P, 0.1)
    scalar = tensor_factors(P, C, Springs(kn=1000.0, ks=400.0, gt=50.0))
    spread = tensor_factors(P, C, Springs(kn=np.full(C.n, 1000.0), ks=np.full(C.n, 400.0), gt=np.full(C.n, 50.0)))
    assert scalar.shape == (P.n, 6, 3)
    np.testing.assert_array_equal(scalar, spread)
    counts = np.bincount(np.concatenate([C.i, C.j]), minlength=P.n)
    assert np.all(scalar[counts == 0] == 0) and np.all(scalar[counts > 0, 0, 0] > 0)  # k11 l1^2 sums are positive
