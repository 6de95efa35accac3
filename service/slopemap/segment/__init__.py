"""Ground segmentation of raw LiDAR clouds, behind one small interface.

A :class:`GroundSegmenter` takes a cloud in its sensor's frame (z up, the sensor at the origin)
and the sensor's height, and returns a :class:`Segmentation`: a ground mask and every point's
height above the ground. Every segmenter hands its labels to :func:`~slopemap.segment.base.finish`,
which refines them (:mod:`slopemap.segment.refine`: roofs and object bases off the ground) before
the heights are taken. :func:`make_segmenter` builds the one ``SegmentationParams.method`` names;
Patchwork++ (``pypatchworkpp``, imported only when built) is the one there is. numpy, OpenCV and
the refinement's compiled graph components (:mod:`slopemap.compiled.components`); no transport here.
"""

from slopemap.segment.base import GroundSegmenter, Segmentation, check_cloud
from slopemap.segment.height import height_above_ground
from slopemap.segment.params import METHODS, SegmentationParams


def make_segmenter(params: SegmentationParams = SegmentationParams()) -> GroundSegmenter:
    """The segmenter ``params.method`` names; ``ValueError`` for a method there is none of."""
    if params.method == "patchworkpp":
        from slopemap.segment.patchwork import PatchworkSegmenter

        return PatchworkSegmenter(params)
    raise ValueError(f"unknown ground segmentation method {params.method!r}; choose one of {', '.join(METHODS)}")


__all__ = ["METHODS", "GroundSegmenter", "Segmentation", "SegmentationParams", "check_cloud",
           "height_above_ground", "make_segmenter"]
