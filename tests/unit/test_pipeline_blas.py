"""numpy's BLAS threads capped (``compute.threads``): every OpenBLAS the process loaded takes the cap,
and a rotation of the points gives the same bits on one thread as on several."""

from __future__ import annotations

import numpy as np

from slopemap.pipeline.blas import cap_blas_threads


def test_every_loaded_openblas_takes_the_cap_and_the_rotation_keeps_its_bits():
    rng = np.random.default_rng(3)
    xyz = rng.normal(0.0, 20.0, (131_072, 3)).astype(np.float32)
    r = np.linalg.qr(rng.normal(size=(3, 3)))[0].astype(np.float32)
    try:
        many = cap_blas_threads(2)
        rotated_many = xyz @ r.T
        one = cap_blas_threads(1)
        rotated_one = xyz @ r.T
    finally:
        cap_blas_threads(1)
    assert one and set(one) == {1} and all(n >= 1 for n in many)  # numpy's wheels bundle one
    assert np.array_equal(rotated_one, rotated_many)


def test_zero_leaves_the_threads_as_they_are():
    assert cap_blas_threads(0) == []
