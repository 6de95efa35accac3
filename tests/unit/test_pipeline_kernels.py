"""Which loops the service's pipeline runs: the compiled ones by default, the numpy reference on
request, and a bad name refused naming the key."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from slopemap import wire
from slopemap.config import ConfigError, load
from slopemap.core.kernels import NUMPY
from slopemap.core.pose import Pose
from slopemap.pipeline import Counters, Pipeline, UpdateTimes
from slopemap.pipeline.pipeline import kernels_named


def _pipeline(**flags):
    cfg = load(flags=flags).config
    return Pipeline(cfg, Counters(), UpdateTimes(), logging.getLogger("test"))


def test_the_pipeline_runs_the_compiled_loops_by_default_and_numpy_when_asked():
    assert _pipeline().mapper.kernels.name == "compiled"
    assert _pipeline(**{"compute.kernels": "numpy"}).mapper.kernels is NUMPY


def test_a_bad_kernels_name_names_the_key():
    with pytest.raises(ConfigError, match="compute.kernels"):
        load(flags={"compute.kernels": "fortran"})
    with pytest.raises(ValueError, match="compute.kernels"):
        kernels_named("fortran")


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("with_roughness", [False, True])
@pytest.mark.parametrize("frame", ["odom", "base_link"])
def test_after_the_warm_up_a_cloud_compiles_nothing(dtype, with_roughness, frame):
    # A specialisation first compiled by a real cloud costs its first update about half a second,
    # on a service that said it was ready: the warm-up must cover what clouds bring.
    from slopemap import compiled

    p = _pipeline()
    compiled.warm_up()
    signatures = {d.__name__: len(d.signatures) for d in compiled._dispatchers()}
    x, y = np.meshgrid(np.arange(-10.0, 10.0, 0.2), np.arange(-10.0, 10.0, 0.2))
    xyz = np.column_stack([x.ravel(), y.ravel(), 0.1 * x.ravel()]).astype(dtype)
    rough = np.zeros(len(xyz), dtype) if with_roughness else None
    stamp = 1_700_000_000_000_000_000
    for k in range(2):
        for dt in (-50_000_000, 50_000_000):
            p.on_pose(wire.encode_pose_msgpack(Pose(stamp + k * 10**8 + dt, (0.0, 0.0, 0.0)), "odom"))
        p.process_cloud(wire.encode_cloud_msgpack(xyz, rough, stamp + k * 10**8, frame))
    assert p.counters.snapshot().get("clouds_processed") == 2
    assert {d.__name__: len(d.signatures) for d in compiled._dispatchers()} == signatures


def test_a_cloud_with_no_finite_point_is_refused_with_its_reason_not_mapped():
    p = _pipeline()
    stamp = 1_700_000_000_000_000_000
    for dt in (-50_000_000, 50_000_000):
        p.on_pose(wire.encode_pose_msgpack(Pose(stamp + dt, (0.0, 0.0, 0.0)), "odom"))
    nan = np.full((500, 3), np.nan, np.float32)
    assert p.process_cloud(wire.encode_cloud_msgpack(nan, None, stamp, "odom")) is None
    counts = p.counters.snapshot()
    assert counts.get("clouds_rejected_no_finite_points") == 1 and not counts.get("clouds_processed")
    assert "no_finite_points" in p.last_error and p.latest is None


def test_the_pipeline_splits_the_compiled_loops_over_compute_threads():
    assert _pipeline(**{"compute.threads": 2}).mapper.kernels.name == "compiled on 2 threads"
    assert _pipeline(**{"compute.threads": 2, "compute.kernels": "numpy"}).mapper.kernels is NUMPY


_WARMED_IN_A_FRESH_INTERPRETER = """
import json, sys
from slopemap import compiled
compiled.warm_up(raw_clouds=sys.argv[1] == "raw")
print(json.dumps({m.__name__.rsplit(".", 1)[1]: sum(len(d.signatures) for d in compiled._dispatchers((m,)))
                  for m in compiled._MODULES}))
"""


@pytest.mark.parametrize("raw", [False, True])
def test_the_raw_cloud_kernels_are_warmed_only_for_a_service_with_raw_sources(raw):
    # They take longer to compile than the map's own, and a service of ground clouds never calls them.
    import json
    import subprocess
    import sys

    run = subprocess.run([sys.executable, "-c", _WARMED_IN_A_FRESH_INTERPRETER, "raw" if raw else "ground"],
                         capture_output=True, text=True, timeout=300, check=True)
    specialisations = json.loads(run.stdout)
    assert all(specialisations[m] > 0 for m in ("binning", "fill", "fusion", "layers"))
    assert all((specialisations[m] > 0) == raw for m in ("components", "heights", "points", "rays"))
