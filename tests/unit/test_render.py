"""The renderer: colours where the layers say, row 0 at the bottom."""

import math

import cv2
import numpy as np
import pytest

from slopemap import render


def _layers(rows=6, cols=8):
    slope = np.zeros((rows, cols), np.float32)
    lethal = np.zeros((rows, cols), np.uint8)
    veg = np.zeros((rows, cols), np.uint8)
    return {"slope": slope, "lethal": lethal, "vegetation": veg}


def _px(img, row, col, rows, scale):
    """Colour of cell (row, col) in an image of a ``rows``-row map drawn at ``scale``."""
    y = (rows - 1 - row) * scale + scale // 2
    return tuple(int(v) for v in img[y, col * scale + scale // 2])


def test_colours_follow_the_layers_and_row_zero_is_at_the_bottom():
    L = _layers()
    L["slope"][0, 0] = np.nan
    L["lethal"][0, 0] = 255
    L["slope"][0, 1] = math.radians(30.0)
    L["lethal"][0, 1] = 1
    L["slope"][5, 2] = math.radians(20.0)
    L["vegetation"][5, 2] = 1
    L["slope"][3, 3] = math.radians(8.0)
    img = render.render_map(L, render.Decor(scale=4))
    assert img.shape == (24, 32, 3) and img.dtype == np.uint8
    assert _px(img, 0, 0, 6, 4) in (render.UNKNOWN_BGR, render.UNKNOWN_ALT_BGR)
    assert _px(img, 0, 1, 6, 4) == render.LETHAL_BGR
    assert _px(img, 5, 2, 6, 4) == render.VEGETATION_BGR
    # Row 0 is the bottom of the image: the lethal cell is in the last pixel rows.
    assert tuple(img[-1, 4]) == render.LETHAL_BGR and tuple(img[0, 4]) != render.LETHAL_BGR
    flat = _px(img, 3, 4, 6, 4)
    mid = _px(img, 3, 3, 6, 4)
    assert flat == (render.FLAT_GREY,) * 3
    assert mid[0] == mid[1] == mid[2] and render.LETHAL_GREY < mid[0] < render.FLAT_GREY


def test_grey_darkens_with_slope_and_unknown_is_never_grey():
    L = _layers(1, 5)
    L["slope"][0] = np.radians([0.0, 4.0, 8.0, 12.0, 16.0])
    img = render.render_map(L, render.Decor(scale=1))
    greys = img[0, :, 0].astype(int)
    assert np.all(np.diff(greys) < 0)
    u = np.array(render.UNKNOWN_BGR)
    assert len(set(u.tolist())) > 1  # a hue, not a grey level


def test_without_slope_layer_unknown_comes_from_lethal():
    lethal = np.array([[255, 1, 0]], np.uint8)
    img = render.render_map({"lethal": lethal}, render.Decor(scale=1))
    assert tuple(img[0, 0]) in (render.UNKNOWN_BGR, render.UNKNOWN_ALT_BGR)
    assert tuple(img[0, 1]) == render.LETHAL_BGR
    with pytest.raises(ValueError, match="slope"):
        render.render_map({"vegetation": lethal})


def test_vehicle_marker_title_legend_and_side_by_side():
    L = _layers(20, 20)
    plain = render.render_map(L, render.Decor(scale=4))
    marked = render.render_map(L, render.Decor(scale=4, vehicle_rc=(2.0, 10.0), vehicle_yaw_rad=0.0))
    diff = np.any(marked != plain, axis=2)
    ys, xs = np.nonzero(diff)
    assert diff.any() and ys.mean() > 60  # row 2 is near the bottom
    assert abs(xs.min() - 42) < 12 and xs.max() > 42 + 10  # heading tick points east
    titled = render.render_map(L, render.Decor(scale=4, title="t", legend=True))
    assert titled.shape[0] > plain.shape[0] and titled.shape[1] == plain.shape[1]
    both = render.side_by_side(L, {"slope": L["slope"], "lethal": L["lethal"]}, scale=2)
    assert both.shape[1] > 2 * 40
    with pytest.raises(ValueError, match="scale"):
        render.render_map(L, render.Decor(scale=0))


def test_write_png_round_trip(tmp_path):
    L = _layers()
    L["lethal"][2, 2] = 1
    img = render.render_map(L, render.Decor(scale=3))
    path = tmp_path / "map.png"
    render.write_png(str(path), img)
    np.testing.assert_array_equal(cv2.imread(str(path)), img)
    with pytest.raises(ValueError):
        render.write_png(str(path), img.astype(np.float32))


def test_heading_roses_draw_allowed_spokes_long_and_green_blocked_short_and_red():
    rows = cols = 9
    layers = _layers(rows, cols)
    layers["headings_blocked"] = np.zeros((rows, cols), np.uint16)
    layers["headings_blocked"][4, 4] = 0b0000_0001  # heading 0 (east) blocked, 4 bins
    scale, every = 8, 9  # one rose, at cell (4, 4)
    img = render.render_heading_roses(layers, 4, render.Decor(scale=scale, legend=True), every_cells=every)[22:]  # below the title
    cx, cy = int(4.5 * scale), int((rows - 1 - 4 + 0.5) * scale)
    reach = int(0.45 * every * scale)
    north = img[cy - reach + 2, cx].astype(int)  # heading 1 (north, up in the image): allowed, long
    east_near = img[cy, cx + reach // 4].astype(int)  # heading 0: blocked, a short spoke
    east_far = img[cy, cx + reach - 2].astype(int)
    assert north[1] > north[2] and north[1] > 100  # green
    assert east_near[2] > east_near[1] and east_near[2] > 150  # red
    assert abs(int(east_far[0]) - int(east_far[1])) < 20  # nothing drawn that far east: grey ground


def test_heading_roses_leave_unknown_cells_bare_and_refuse_bad_bins():
    layers = _layers(9, 9)
    layers["slope"][:] = np.nan
    layers["headings_blocked"] = np.full((9, 9), 0xFFFF, np.uint16)
    plain = render.render_map(layers, render.Decor(scale=4))
    roses = render.render_heading_roses(layers, 16, render.Decor(scale=4, legend=True), every_cells=3)
    assert np.array_equal(roses[22:], plain)  # no rose, and no key promising them
    with pytest.raises(ValueError, match="heading_bins"):
        render.render_heading_roses(layers, 17)
    with pytest.raises(ValueError, match="every_cells"):
        render.render_heading_roses(layers, 16, every_cells=0)


def _bar_run(strip):
    """``(first x, length)`` of the black run along row 11 of a scale bar strip."""
    xs = np.nonzero(np.all(strip[11] == 0, axis=1))[0]
    assert xs.size and np.all(np.diff(xs) == 1)
    return int(xs[0]), int(xs.size)


def test_a_resolution_adds_a_scale_bar_of_a_round_length_below_the_map():
    L = _layers(20, 40)  # 40 cells of 0.5 m = 20 m wide: a third is 6.7 m, so the bar is 5 m
    img = render.render_map(L, render.Decor(scale=4, resolution_m=0.5))
    assert img.shape == (20 * 4 + 22, 40 * 4, 3)
    assert np.array_equal(img[:80], render.render_map(L, render.Decor(scale=4)))  # the map itself is untouched
    x0, length = _bar_run(img[80:])
    assert (x0, length) == (8, 5 / 0.5 * 4)


def test_without_a_resolution_there_is_no_scale_bar():
    L = _layers(20, 40)
    key = render.legend_strip(160)
    assert render.render_map(L, render.Decor(scale=4, title="t", legend=True)).shape[0] == 80 + 22 + key.shape[0]


def test_the_scale_bar_sits_between_the_map_and_the_legend():
    L = _layers(20, 40)
    img = render.render_map(L, render.Decor(scale=2, title="t", legend=True, resolution_m=0.25))
    bar = img[22 + 40: 22 + 40 + 22]
    assert _bar_run(bar)[1] == 2 / 0.25 * 2  # 10 m wide: the bar is 2 m
    key = render.legend_strip(80)
    assert np.array_equal(img[-key.shape[0]:], key)


@pytest.mark.parametrize(("width_m", "bar_m"), [(50.0, 10.0), (20.0, 5.0), (6.0, 2.0), (2.9, 0.5), (3.0, 1.0)])
def test_the_scale_bar_is_the_largest_1_2_5_step_within_a_third_of_the_width(width_m, bar_m):
    assert render.scale_bar_length_m(width_m) == pytest.approx(bar_m)


def test_cost_is_unknown_checker_free_light_graded_grey_and_lethal_red():
    cost = np.array([[-1, 0, 1, 50, 99, 100]], np.int8)
    img = render.render_layer("cost", cost, render.Decor(scale=1))
    assert tuple(img[0, 0]) in (render.UNKNOWN_BGR, render.UNKNOWN_ALT_BGR)
    assert tuple(img[0, 1]) == (render.FLAT_GREY,) * 3
    graded = img[0, 2:5].astype(int)
    assert np.all(graded[:, 0] == graded[:, 1]) and np.all(graded[:, 1] == graded[:, 2])  # greys
    assert render.FLAT_GREY > graded[0, 0] > graded[1, 0] > graded[2, 0] == render.LETHAL_GREY
    assert tuple(img[0, 5]) == render.LETHAL_BGR


def test_a_cost_no_occupancy_grid_can_hold_is_drawn_unknown_not_free():
    img = render.colour_cost(np.array([[-5, 101, 127]], np.int8))
    assert all(tuple(p) in (render.UNKNOWN_BGR, render.UNKNOWN_ALT_BGR) for p in img[0])


def test_any_other_layer_is_a_grey_ramp_of_its_finite_values_light_to_dark():
    rough = np.array([[0.2, np.nan, 0.6, 1.0]], np.float32)
    cells, span = render.colour_values("roughness", rough)
    assert span == pytest.approx((0.2, 1.0))
    assert tuple(cells[0, 0]) == (render.FLAT_GREY,) * 3 and tuple(cells[0, 3]) == (render.LETHAL_GREY,) * 3
    assert tuple(cells[0, 1]) in (render.UNKNOWN_BGR, render.UNKNOWN_ALT_BGR)
    assert render.FLAT_GREY > cells[0, 2, 0] > render.LETHAL_GREY


def test_an_integer_layer_reads_its_own_unknown_value_as_unknown():
    blocked = np.array([[0, 0xFFFF, 3]], np.uint16)
    cells, span = render.colour_values("headings_blocked", blocked)
    assert span == (0.0, 3.0)
    assert tuple(cells[0, 1]) in (render.UNKNOWN_BGR, render.UNKNOWN_ALT_BGR)


def test_a_generic_layer_puts_its_value_range_in_the_title():
    from slopemap.render.maps import _text_strip

    height = np.array([[1.5, 2.25], [np.nan, 3.0]], np.float32)
    img = render.render_layer("height", height, render.Decor(scale=8, title="robot seq 3"))
    assert np.array_equal(img[:22], _text_strip("height 1.5 (light) .. 3 (dark); robot seq 3", 16))
    empty = render.render_layer("height", np.full((2, 2), np.nan, np.float32), render.Decor(scale=8, title="t"))
    assert np.array_equal(empty[:22], _text_strip("height no known cells; t", 16))


# --- what the pictures say --------------------------------------------------------------------


def _swatches(strip: np.ndarray) -> set[tuple[int, int, int]]:
    """The fill colours of a key strip's swatches (the pixel inside each 12 px box)."""
    return {tuple(int(v) for v in strip[y + 11, x + 6]) for y in range(0, strip.shape[0], 22)
            for x in range(strip.shape[1] - 12) if tuple(strip[y + 5, x]) == (0, 0, 0) and
            tuple(strip[y + 5, x + 12]) == (0, 0, 0) and tuple(strip[y + 16, x]) == (0, 0, 0)}


def test_the_slope_key_states_the_degrees_of_its_greys_up_to_the_lethal_threshold():
    key = render.maps.slope_key(16.7)
    assert [label for label, _ in key] == ["flat 0 deg", "5 deg", "10 deg", "steep 15 deg", "lethal > 16.7 deg"]
    # each swatch is the ramp's grey at its slope: a 5 deg plane shows the "5 deg" grey, not flat's
    plane = render.colour_cells({"slope": np.full((2, 2), math.radians(5.0), np.float32)}, lethal_slope_deg=16.7)
    assert tuple(int(v) for v in plane[0, 0]) == key[1][1] and key[1][1] != key[0][1]


def test_a_legend_shows_the_entries_a_caller_drew_over_the_map():
    orange = (0, 140, 255)
    img = render.render_map(_layers(20, 60), render.Decor(scale=4, legend=True, key_extra=(("obstacle", orange),)))
    key = img[20 * 4:]
    assert orange in _swatches(key) and render.LETHAL_BGR in _swatches(key)


def test_blocked_spokes_stay_visible_on_lethal_red():
    rows = cols = 9
    layers = _layers(rows, cols)
    layers["lethal"][:] = 1
    layers["headings_blocked"] = np.full((rows, cols), 0xFF, np.uint16)  # 8 bins, every heading blocked
    scale = 8
    img = render.render_heading_roses(layers, 8, render.Decor(scale=scale), every_cells=9)[22:]
    cx, cy = int(4.5 * scale), int((rows - 1 - 4 + 0.5) * scale)
    reach = int(0.45 * 9 * scale * 0.35)
    spoke = [tuple(int(v) for v in img[cy, cx + d]) for d in range(2, reach)]  # heading 0, east
    assert all(p != render.LETHAL_BGR for p in spoke)
    edge = [tuple(int(v) for v in img[cy - 1, cx + d]) for d in range(2, reach)]  # its dark edge
    assert all(max(p) < 120 for p in edge), edge


def test_a_roses_picture_of_a_map_with_no_known_headings_says_so_and_draws_no_key():
    layers = _layers(9, 9)
    layers["slope"][:] = np.nan
    layers["headings_blocked"] = np.full((9, 9), 0xFFFF, np.uint16)
    img = render.render_heading_roses(layers, 16, render.Decor(scale=4, title="seq 3, STALE", legend=True),
                                      every_cells=3)
    assert img.shape[0] == 22 + 9 * 4  # the title, the map, no key
    assert render.roses_title("seq 3, STALE", 0) == ("seq 3, STALE: no headings drawn: no cell has known headings "
                                                     "(a stale or empty map)")
    assert "allowed headings (green)" in render.roses_title("seq 3", 5)
