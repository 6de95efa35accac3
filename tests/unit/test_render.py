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
    img = render.render_map(L, scale=4)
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
    img = render.render_map(L, scale=1)
    greys = img[0, :, 0].astype(int)
    assert np.all(np.diff(greys) < 0)
    u = np.array(render.UNKNOWN_BGR)
    assert len(set(u.tolist())) > 1  # a hue, not a grey level


def test_without_slope_layer_unknown_comes_from_lethal():
    lethal = np.array([[255, 1, 0]], np.uint8)
    img = render.render_map({"lethal": lethal}, scale=1)
    assert tuple(img[0, 0]) in (render.UNKNOWN_BGR, render.UNKNOWN_ALT_BGR)
    assert tuple(img[0, 1]) == render.LETHAL_BGR
    with pytest.raises(ValueError, match="slope"):
        render.render_map({"vegetation": lethal})


def test_vehicle_marker_title_legend_and_side_by_side():
    L = _layers(20, 20)
    plain = render.render_map(L, scale=4)
    marked = render.render_map(L, scale=4, vehicle_rc=(2.0, 10.0), vehicle_yaw_rad=0.0)
    diff = np.any(marked != plain, axis=2)
    ys, xs = np.nonzero(diff)
    assert diff.any() and ys.mean() > 60  # row 2 is near the bottom
    assert abs(xs.min() - 42) < 12 and xs.max() > 42 + 10  # heading tick points east
    titled = render.render_map(L, scale=4, title="t", legend=True)
    assert titled.shape[0] > plain.shape[0] and titled.shape[1] == plain.shape[1]
    both = render.side_by_side(L, {"slope": L["slope"], "lethal": L["lethal"]}, scale=2)
    assert both.shape[1] > 2 * 40
    with pytest.raises(ValueError, match="scale"):
        render.render_map(L, scale=0)


def test_write_png_round_trip(tmp_path):
    L = _layers()
    L["lethal"][2, 2] = 1
    img = render.render_map(L, scale=3)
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
    img = render.render_heading_roses(layers, 4, scale=scale, every_cells=every)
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
    plain = render.render_map(layers, scale=4)
    assert np.array_equal(render.render_heading_roses(layers, 16, scale=4, every_cells=3), plain)
    with pytest.raises(ValueError, match="heading_bins"):
        render.render_heading_roses(layers, 17)
    with pytest.raises(ValueError, match="every_cells"):
        render.render_heading_roses(layers, 16, every_cells=0)
