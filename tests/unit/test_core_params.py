"""Parameters: paper defaults, and errors that name the parameter; one check for the core and the
segmentation, which never takes a bool for a number."""

import dataclasses
import math
import typing

import pytest

from slopemap.core.fields import ParamError
from slopemap.core.params import CoreParams, FusionParams, GridParams, InstantParams, LethalParams, TraverseParams
from slopemap.segment import SegmentationParams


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


def test_traverse_defaults():
    t = CoreParams().traverse
    assert t == TraverseParams() and t.enabled
    assert (t.max_pitch_up_deg, t.max_pitch_down_deg, t.max_roll_deg, t.heading_bins) == (25.0, 25.0, 15.0, 16)
    assert t.speed_table == ((0.0, 5.0), (10.0, 2.5), (16.7, 1.0))
    assert t.max_speed_mps is None and t.max_speed() == 5.0 and t.roughness_speed_gain == 0.0
    assert TraverseParams(max_speed_mps=3.0).max_speed() == 3.0


@pytest.mark.parametrize("key, value", [
    ("speed_table", ((0.0, 5.0), (10.0, 2.5), (8.0, 1.0))),  # not increasing
    ("speed_table", ((0.0, 5.0), (10.0, 2.5), (10.0, 1.0))),  # equal slopes
    ("speed_table", ()),
    ("speed_table", ((0.0, 5.0, 1.0),)),
    ("speed_table", ((-1.0, 5.0),)),
    ("speed_table", ((90.0, 5.0),)),
    ("speed_table", ((0.0, math.nan),)),
    ("speed_table", ((0.0, 5.0), (10.0, -0.5))),  # a negative speed
    ("speed_table", 5.0),
    ("heading_bins", 0),
    ("heading_bins", 17),
    ("heading_bins", 4.0),
    ("max_pitch_up_deg", -5.0),
    ("max_pitch_up_deg", 0.0),
    ("max_pitch_down_deg", 90.0),
    ("max_roll_deg", 120.0),
    ("max_roll_deg", math.inf),
    ("max_speed_mps", 0.0),
    ("max_speed_mps", math.nan),
    ("roughness_speed_gain", -0.1),
])
def test_traverse_refusals_raise_a_value_error_starting_with_the_field_name(key, value):
    with pytest.raises(ValueError, match=f"^{key} must "):
        TraverseParams(**{key: value})


def test_a_speed_table_of_lists_becomes_a_tuple_of_float_pairs():
    t = TraverseParams(speed_table=[[0, 4], [10, 2]])
    assert t.speed_table == ((0.0, 4.0), (10.0, 2.0))
    assert all(isinstance(v, float) for point in t.speed_table for v in point)
    assert hash(t) == hash(TraverseParams(speed_table=((0.0, 4.0), (10.0, 2.0))))


def _parameter_dataclasses() -> list[type]:
    from slopemap.core import params
    from slopemap.segment.params import SegmentationParams

    found = [obj for obj in vars(params).values() if isinstance(obj, type) and dataclasses.is_dataclass(obj)]
    return [*found, SegmentationParams]


def _number_fields() -> list[tuple[type, str, object]]:
    """``(class, field, annotation)`` of every field of the core's and the segmentation's parameters
    that holds a number, or numbers."""
    out = []
    for cls in _parameter_dataclasses():
        hints = typing.get_type_hints(cls)
        for field in dataclasses.fields(cls):
            ann = hints[field.name]
            leaves = {ann, *typing.get_args(ann), *(a for arg in typing.get_args(ann) for a in typing.get_args(arg))}
            if leaves & {int, float}:
                out.append((cls, field.name, ann))
    return out


def test_every_parameter_dataclass_is_covered():
    names = {cls.__name__ for cls in _parameter_dataclasses()}
    assert names == {"CoreParams", "GridParams", "InstantParams", "FusionParams", "LethalParams", "TraverseParams",
                     "ObstacleParams", "SegmentationParams"}
    assert len(_number_fields()) > 40


@pytest.mark.parametrize("cls, name, ann", _number_fields(), ids=lambda v: getattr(v, "__name__", str(v)))
def test_a_bool_is_never_a_number(cls, name, ann):
    default = getattr(cls(), name)
    if isinstance(default, tuple):  # a bool among the numbers of a tuple
        value = tuple((True, *point[1:]) if isinstance(point, tuple) else True for point in default[:1]) + default[1:]
    else:
        value = True
    with pytest.raises(ParamError) as err:
        cls(**{name: value})
    assert err.value.field == name and err.value.message.startswith("must be ")


def test_a_params_error_carries_the_field_and_a_sentence():
    with pytest.raises(ParamError) as err:
        LethalParams(lethal_slope_deg=120.0)
    assert isinstance(err.value, ValueError)
    assert (err.value.field, err.value.message) == ("lethal_slope_deg", "must be in (0, 90) deg, got 120.0")
    assert str(err.value) == "lethal_slope_deg must be in (0, 90) deg, got 120.0"


def test_the_core_and_the_segmentation_check_with_one_helper():
    from slopemap.core import fields, params
    from slopemap.segment import params as segment_params

    assert params.check is fields.check and segment_params.check is fields.check
    assert segment_params.finite is fields.finite and segment_params.integer is fields.integer
    with pytest.raises(ParamError) as err:
        SegmentationParams(num_iter=0)
    assert err.value.field == "num_iter"


def test_integers_are_numbers_and_floats_are_not_integers():
    assert GridParams(resolution_m=1, size_m=40).resolution_m == 1
    with pytest.raises(ParamError, match="^tile_size must be an integer"):
        GridParams(tile_size=128.0)
