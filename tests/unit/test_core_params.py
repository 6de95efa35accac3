"""Parameters: paper defaults, and errors that name the parameter."""

import math

import pytest

from slopemap.core.params import CoreParams, FusionParams, GridParams, InstantParams, LethalParams


def test_defaults_reproduce_the_paper():
    p = CoreParams()
    assert p.grid.resolution_m == 0.3 and p.grid.cells == 167
    assert p.instant.hole_fill_passes == 2
    f = p.fusion
    assert (f.variance_base, f.variance_per_m, f.variance_far_gain, f.variance_far_start_m) == (1.0, 0.1, 5.0, 20.0)
    assert f.process_noise == 0.0 and f.variance_floor == 0.0 and f.direction_min_slope_deg == 0.0
    assert p.lethal.lethal_slope_deg == pytest.approx(math.degrees(math.atan(0.30)), abs=0.01)


@pytest.mark.parametrize("factory, key, value", [
    (GridParams, "resolution_m", 0.0),
    (GridParams, "size_m", -1.0),
    (GridParams, "size_m", 1e6),
    (GridParams, "tile_size", 3),
    (InstantParams, "hole_fill_max_m", -0.1),
    (InstantParams, "hole_fill_passes", 99),
    (InstantParams, "min_points_per_cell", 0),
    (FusionParams, "variance_base", 0.0),
    (FusionParams, "variance_per_m", math.nan),
    (FusionParams, "process_noise", -1.0),
    (FusionParams, "direction_min_slope_deg", 95.0),
    (LethalParams, "lethal_slope_deg", 120.0),
    (LethalParams, "alignment_max_deg", -5.0),
    (LethalParams, "vehicle_size_m", math.inf),
])
def test_out_of_range_values_raise_a_value_error_naming_the_parameter(factory, key, value):
    with pytest.raises(ValueError, match=key):
        factory(**{key: value})


def test_params_are_frozen():
    p = LethalParams()
    with pytest.raises(AttributeError):
        p.lethal_slope_deg = 10.0  # type: ignore[misc]
