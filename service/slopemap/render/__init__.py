"""Slope maps as images in the paper's colours (numpy and OpenCV only): :mod:`~slopemap.render.maps`,
and the allowed headings as roses on them, :mod:`~slopemap.render.headings`."""

from slopemap.render.headings import render_heading_roses
from slopemap.render.maps import (
    CANOPY_BGR,
    FLAT_GREY,
    LETHAL_BGR,
    LETHAL_GREY,
    UNKNOWN_ALT_BGR,
    UNKNOWN_BGR,
    VEGETATION_BGR,
    VEHICLE_BGR,
    colour_cells,
    legend_strip,
    render_map,
    side_by_side,
    vehicle_cell,
    write_png,
)

__all__ = ["CANOPY_BGR", "FLAT_GREY", "LETHAL_BGR", "LETHAL_GREY", "UNKNOWN_ALT_BGR", "UNKNOWN_BGR", "VEGETATION_BGR",
           "VEHICLE_BGR", "colour_cells", "legend_strip", "render_heading_roses", "render_map", "side_by_side",
           "vehicle_cell", "write_png"]
