"""Which loops the service's pipeline runs: the compiled ones by default, the numpy reference on
request, and a bad name refused naming the key."""

from __future__ import annotations

import logging

import pytest

from slopemap.config import ConfigError, load
from slopemap.core.kernels import NUMPY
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
