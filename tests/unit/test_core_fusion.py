"""The 1-D Kalman update (eqs. 4-10), checked against the equations by hand."""

import math

import numpy as np
import pytest

from slopemap.core import fusion
from slopemap.core.params import FusionParams

P = FusionParams()


def test_measurement_variance_follows_eq4_with_its_four_coefficients():
    d = np.array([0.0, 10.0, 20.0, 30.0], np.float32)
    np.testing.assert_allclose(fusion.measurement_variance(d, P), [1.0, 2.0, 3.0, 1 + 3 + 50], rtol=1e-6)
    custom = FusionParams(variance_base=2.0, variance_per_m=0.5, variance_far_gain=1.0, variance_far_start_m=5.0)
    np.testing.assert_allclose(fusion.measurement_variance(np.float32([10.0]), custom), [2 + 5 + 5])


def _one(v):
    return np.array([v], np.float32)


def test_first_observation_takes_the_measurement_and_its_variance():
    value, var, known = fusion.update_scalar(_one(np.nan), _one(np.nan), np.array([False]), _one(0.2),
                                             _one(3.0), np.array([True]), P)
    assert value[0] == pytest.approx(0.2) and var[0] == pytest.approx(3.0) and known[0]


def test_kalman_gain_and_variance_match_eqs_5_7_9_by_hand():
    m, v = 0.10, 2.0
    m_new, v_new = 0.30, 3.0
    k = v / (v + v_new)  # eq. 5
    value, var, _ = fusion.update_scalar(_one(m), _one(v), np.array([True]), _one(m_new), _one(v_new),
                                         np.array([True]), P)
    assert value[0] == pytest.approx(m * (1 - k) + m_new * k, rel=1e-6)  # eq. 7
    assert var[0] == pytest.approx((1 - k) * v, rel=1e-6)  # eq. 9
    # A second update uses the shrunk variance.
    k2 = var[0] / (var[0] + v_new)
    value2, var2, _ = fusion.update_scalar(value, var, np.array([True]), _one(0.0), _one(v_new), np.array([True]), P)
    assert value2[0] == pytest.approx(value[0] * (1 - k2), rel=1e-6)
    assert var2[0] == pytest.approx((1 - k2) * var[0], rel=1e-6)


def test_unobserved_cells_keep_their_state_and_inputs_are_not_written():
    value, var, known = _one(0.5), _one(1.0), np.array([True])
    value.flags.writeable = var.flags.writeable = known.flags.writeable = False
    out = fusion.update_scalar(value, var, known, _one(9.0), _one(1.0), np.array([False]), P)
    assert out[0][0] == 0.5 and out[1][0] == 1.0


def test_equal_weights_average_and_n_updates_give_the_running_mean():
    rng = np.random.default_rng(3)
    samples = rng.normal(size=20).astype(np.float32)
    value, var, known = _one(np.nan), _one(np.nan), np.array([False])
    for s in samples:
        value, var, known = fusion.update_scalar(value, var, known, _one(s), _one(1.0), np.array([True]), P)
    assert value[0] == pytest.approx(samples.mean(), abs=1e-5)
    assert var[0] == pytest.approx(1.0 / 20, rel=1e-5)


@pytest.mark.parametrize("a_deg, b_deg, expected_deg", [(-179.0, 179.0, 180.0), (179.0, -179.0, 180.0),
                                                        (170.0, -150.0, -170.0), (-10.0, 30.0, 10.0)])
def test_angle_update_uses_the_wrapped_innovation(a_deg, b_deg, expected_deg):
    a, b = math.radians(a_deg), math.radians(b_deg)
    angle, var, _ = fusion.update_angle(_one(a), _one(1.0), np.array([True]), _one(b), _one(1.0), np.array([True]), P)
    got = math.degrees(angle[0])
    assert abs((got - expected_deg + 180) % 360 - 180) < 1e-3
    assert -180.0 < got <= 180.0 + 1e-4
    assert var[0] == pytest.approx(0.5)


def test_wrap_angle_range_is_half_open_at_minus_pi():
    w = fusion.wrap_angle(np.array([-math.pi, math.pi, 3 * math.pi, -3 * math.pi + 0.1, 0.0], np.float64))
    assert (w > -math.pi).all() and (w <= math.pi).all()
    np.testing.assert_allclose(w[:2], [math.pi, math.pi])
    assert w[3] == pytest.approx(-math.pi + 0.1)


def test_process_noise_and_variance_floor_are_applied_only_when_set():
    noisy = FusionParams(process_noise=0.5, variance_floor=0.25)
    var = fusion.predict(_one(1.0), np.array([True]), noisy)
    assert var[0] == pytest.approx(1.5)
    assert fusion.predict(_one(1.0), np.array([True]), P)[0] == 1.0
    _, v, _ = fusion.update_scalar(_one(0.0), _one(0.01), np.array([True]), _one(1.0), _one(1.0),
                                   np.array([True]), noisy)
    assert v[0] == pytest.approx(0.25)
