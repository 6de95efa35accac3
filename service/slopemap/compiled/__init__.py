"""The core's binning, hole fill and fusion steps compiled with numba: the same bits as the numpy
reference, in a fraction of its time at high resolution (README, "Measured numbers").

The core stays numpy and OpenCV only; this package plugs into it as a
:class:`slopemap.core.kernels.Kernels` pair (``compute.kernels = "compiled"``, the default).
numba compiles on first use and caches the machine code on disk beside these modules;
:func:`warm_up` does that before a service says it is ready.
"""

from __future__ import annotations

from slopemap.compiled import binning, fill, fusion
from slopemap.core.kernels import Kernels



def warm_up() -> None:
    """Compile, or load from the cache, every specialisation a service uses."""
    binning.warm_up()
    fill.warm_up()
    fusion.warm_up()


KERNELS = Kernels("compiled", binning.bin_points, fill.fill_holes, fusion.update_vector, fusion.update_scalar,
                  warm_up)


__all__ = ["KERNELS", "warm_up"]
