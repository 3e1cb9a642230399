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
