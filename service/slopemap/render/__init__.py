"""Slope maps as images in the paper's colours (numpy and OpenCV only): :mod:`~slopemap.render.maps`
(also any single layer, and a metre scale bar), and the allowed headings as roses on them,
:mod:`~slopemap.render.headings`, and driven paths with the roll and pitch felt along them,
:mod:`~slopemap.render.paths`."""

from slopemap.render.headings import render_heading_roses, roses_title
from slopemap.render.maps import (
    CANOPY_BGR,
    FLAT_GREY,
    LETHAL_BGR,
    LETHAL_GREY,
    UNKNOWN_ALT_BGR,
    UNKNOWN_BGR,
    VEGETATION_BGR,
    VEHICLE_BGR,
    Decor,
    colour_cells,
    colour_cost,
    colour_values,
    legend_strip,
    render_layer,
    render_map,
    scale_bar_length_m,
    scale_bar_strip,
    hstack_panels,
    side_by_side,
    vehicle_cell,
    write_png,
)
from slopemap.render.paths import PathMarks, attitude_plot, render_path_panel

__all__ = ["CANOPY_BGR", "FLAT_GREY", "LETHAL_BGR", "LETHAL_GREY", "UNKNOWN_ALT_BGR", "UNKNOWN_BGR", "VEGETATION_BGR",
           "VEHICLE_BGR", "Decor", "PathMarks", "attitude_plot", "colour_cells", "colour_cost", "colour_values", "legend_strip",
           "render_heading_roses", "render_layer", "roses_title", "render_map", "render_path_panel", "scale_bar_length_m",
           "scale_bar_strip", "hstack_panels", "side_by_side", "vehicle_cell", "write_png"]
