"""Refusals on hand-made errors: what each is counted under, what the last error says, what is logged."""

from __future__ import annotations

import logging

import pytest

from slopemap.pipeline.counters import Counters
from slopemap.pipeline.errors import Rejected
from slopemap.pipeline.refusals import Refusals
from slopemap.pipeline.sources import CloudInput
from slopemap.wire import WireError

LOGGER = "slopemap.test.refusals"


def _refusals(rate_limit_s: float = 60.0) -> tuple[Refusals, Counters]:
    counters = Counters()
    return Refusals(counters, logging.getLogger(LOGGER), rate_limit_s), counters


def test_a_refused_pose_is_counted_by_reason_and_becomes_the_last_error():
    refusals, counters = _refusals()
    refusals.pose(Rejected("wrong_frame", "pose frame_id is 'map'"))
    assert counters.get("poses_rejected_wrong_frame") == 1
    assert refusals.last_error == "pose rejected: wrong_frame: pose frame_id is 'map'"


def test_a_refused_cloud_is_counted_for_its_source_too_and_named_in_the_last_error():
    refusals, counters = _refusals()
    refusals.cloud(WireError("truncated", "payload ends early"), CloudInput("front", "robot/front"))
    assert counters.get("clouds_rejected_truncated") == 1
    assert counters.by_source() == {"front": {"clouds_rejected_truncated": 1}}
    assert refusals.last_error == "cloud rejected from front: truncated: payload ends early"


def test_a_cloud_from_no_source_is_counted_in_total_only():
    refusals, counters = _refusals()
    refusals.cloud(WireError("empty", "payload is empty"))
    assert counters.get("clouds_rejected_empty") == 1 and counters.by_source() == {}
    assert refusals.last_error == "cloud rejected: empty: payload is empty"


def test_repeats_of_one_reason_are_all_counted_but_told_once_a_period(caplog):
    refusals, counters = _refusals()
    with caplog.at_level(logging.WARNING, logger=LOGGER):
        for _ in range(3):
            refusals.cloud(WireError("empty", "payload is empty"))
        refusals.pose(WireError("empty", "payload is empty"))  # another reason key: told
    assert counters.get("clouds_rejected_empty") == 3
    assert [r.getMessage() for r in caplog.records] == ["cloud rejected: empty: payload is empty",
                                                         "pose rejected: empty: payload is empty"]


def test_an_internal_error_is_counted_and_logged_with_its_traceback_every_time(caplog):
    refusals, counters = _refusals()
    with caplog.at_level(logging.ERROR, logger=LOGGER):
        for _ in range(2):
            try:
                raise RuntimeError("bug")
            except RuntimeError as exc:
                refusals.internal(exc, CloudInput("front", "robot/front"))
    assert counters.by_source() == {"front": {"clouds_rejected_internal_error": 2}}
    assert refusals.last_error == "internal_error: RuntimeError: bug"
    assert len(caplog.records) == 2 and caplog.records[0].exc_info is not None


def test_a_note_becomes_the_last_error_untold(caplog):
    refusals, counters = _refusals()
    with caplog.at_level(logging.DEBUG, logger=LOGGER):
        refusals.note("bad /tf message")
    assert refusals.last_error == "bad /tf message" and not caplog.records
    assert counters.snapshot() == Counters().snapshot()


@pytest.mark.parametrize("reason", ["too_large", "non_finite"])
def test_the_reason_names_the_counter(reason):
    refusals, counters = _refusals()
    refusals.pose(WireError(reason, "x"))
    assert counters.get(f"poses_rejected_{reason}") == 1
