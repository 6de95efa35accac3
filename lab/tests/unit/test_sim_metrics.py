"""Metrics on hand-made arrays."""

import math

import numpy as np
import pytest

from slopemap_lab.sim import metrics


def _truth(shape, slope=0.0, direction=0.0):
    return {"slope": np.full(shape, slope, np.float32), "slope_dir": np.full(shape, direction, np.float32),
            "lethal": np.zeros(shape, np.uint8), "vegetation": np.zeros(shape, np.uint8)}


def test_slope_rmse_over_known_cells_in_the_mask():
    true = np.zeros((4, 4))
    est = np.full((4, 4), math.radians(3.0), np.float32)
    est[0, 0] = math.radians(40.0)
    est[1, 1] = np.nan
    mask = np.ones((4, 4), bool)
    mask[0, 0] = False
    assert metrics.slope_rmse_deg(est, true, mask) == pytest.approx(3.0, abs=1e-4)
    assert math.isnan(metrics.slope_rmse_deg(est, true, np.zeros((4, 4), bool)))


def test_direction_error_wraps_and_skips_flat_truth():
    true_dir = np.array([[math.radians(179.0), 0.0, 1.0]])
    est = np.array([[math.radians(-179.0), 0.5, np.nan]], np.float32)
    true_slope = np.array([[math.radians(10.0), math.radians(2.0), math.radians(10.0)]])
    d = metrics.direction_error_deg(est, true_dir, true_slope, np.ones((1, 3), bool))
    assert d["cells"] == 1
    assert d["mean"] == pytest.approx(2.0, abs=1e-3)


def test_lethal_scores_ignore_unknown_cells():
    lethal = np.array([[1, 1, 0, 0, 255, 255]], np.uint8)
    true = np.array([[1, 0, 1, 0, 1, 0]], np.uint8)
    s = metrics.lethal_scores(lethal, true, np.ones((1, 6), bool))
    assert (s["tp"], s["fp"], s["fn"]) == (1, 1, 1)
    assert s["precision"] == 0.5 and s["recall"] == 0.5 and s["iou"] == pytest.approx(1 / 3)
    none = metrics.lethal_scores(np.zeros((1, 2), np.uint8), np.zeros((1, 2), np.uint8), np.ones((1, 2), bool))
    assert math.isnan(none["precision"]) and math.isnan(none["iou"])


def test_false_lethal_under_vegetation_with_and_without_filter():
    shape = (20, 20)
    truth = _truth(shape)
    truth["vegetation"][5:15, 5:15] = 1
    slope = np.zeros(shape, np.float32)
    slope[5:15, 5:15] = math.radians(25.0)  # a false slope over the whole patch
    slope[0, 0] = math.radians(25.0)  # a false slope outside vegetation: not counted
    lethal = np.zeros(shape, np.uint8)
    lethal[5:8, 5:15] = 1  # the filter kept 30 of its 100 cells
    layers = {"slope": slope, "lethal": lethal}
    out = metrics.false_lethal_under_vegetation(layers, truth, np.ones(shape, bool), 0.5, kernel_cells=5)
    assert out["filtered_m2"] == pytest.approx(30 * 0.25)
    assert out["candidate_m2"] == pytest.approx(100 * 0.25)
    assert out["unfiltered_m2"] == pytest.approx(100 * 0.25)
    assert out["removed_fraction"] == pytest.approx(0.7)
    truth["lethal"][5:15, 5:15] = 1  # a real slope under vegetation is not a false one
    out = metrics.false_lethal_under_vegetation(layers, truth, np.ones(shape, bool), 0.5)
    assert out["filtered_m2"] == 0.0 and math.isnan(out["removed_fraction"])


def test_disc_and_coverage_and_evaluate():
    shape = (10, 10)
    mask = metrics.disc_mask(shape, 1.0, (0.0, 0.0), (5.0, 5.0), 2.0)
    assert mask[5, 5] and mask[4, 4] and not mask[0, 0] and not mask[5, 8]
    slope = np.full(shape, math.radians(5.0), np.float32)
    slope[:5] = np.nan
    assert metrics.coverage(slope, np.ones(shape, bool)) == 0.5
    layers = {"slope": slope, "slope_dir": np.zeros(shape, np.float32),
              "lethal": np.where(np.isfinite(slope), 0, 255).astype(np.uint8)}
    m = metrics.evaluate(layers, _truth(shape, math.radians(5.0)), metrics.Disc(1.0, (0.0, 0.0), (5.0, 7.0), 2.5))
    assert m["coverage"] == 1.0 and m["slope_rmse_deg"] == pytest.approx(0.0, abs=1e-5)
    assert m["dir_err_mean_deg"] == pytest.approx(0.0, abs=1e-5)
    assert math.isnan(m["lethal_iou"]) and m["false_lethal_veg_m2"] == 0.0
