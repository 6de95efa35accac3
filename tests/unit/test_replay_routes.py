"""Which configured cloud source a bag's PointCloud2 topic is, for the replays."""

from __future__ import annotations

import pytest

from slopemap.bag import BagError
from slopemap.config import validate
from slopemap.recording.routes import route_clouds


def _cfg(*clouds: dict):
    return validate({"keys": {"ns": "robot"}, "input": {"clouds": list(clouds)}})


def test_one_source_takes_the_one_cloud_topic_whatever_its_name():
    routes, notes = route_clouds(_cfg({"key": "{ns}/lidar", "kind": "raw"}), ["/ouster/points"])
    assert routes["/ouster/points"].key == "robot/lidar" and routes["/ouster/points"].kind == "raw"
    assert notes == []


def test_topics_go_to_the_sources_the_bridge_names_them_after():
    cfg = _cfg({"key": "{ns}/front", "kind": "raw"}, {"key": "{ns}/rear", "kind": "ground"})
    routes, notes = route_clouds(cfg, ["/front", "/robot/rear", "/camera/points"])
    assert {t: r.key for t, r in routes.items()} == {"/front": "robot/front", "/robot/rear": "robot/rear"}
    assert notes == ["/camera/points: no cloud source reads this topic; not replayed"]


def test_a_configured_topic_wins_over_the_bridge_names():
    cfg = _cfg({"key": "{ns}/front", "topic": "/sensing/front/points"}, {"key": "{ns}/rear"})
    routes, notes = route_clouds(cfg, ["/front", "/sensing/front/points"])
    assert list(routes) == ["/sensing/front/points"]
    assert "cloud source robot/rear: no topic of the bag feeds it" in notes


def test_a_wildcard_source_makes_a_source_of_each_topic_it_matches():
    cfg = _cfg({"key": "{ns}/lidar/*", "name": "lidars", "kind": "raw"}, {"key": "{ns}/ground"})
    routes, _ = route_clouds(cfg, ["/lidar/left", "/lidar/right"])
    assert {t: (r.key, r.name, r.wildcard) for t, r in routes.items()} == {
        "/lidar/left": ("robot/lidar/left", "lidars:robot/lidar/left", False),
        "/lidar/right": ("robot/lidar/right", "lidars:robot/lidar/right", False)}


def test_a_topic_two_sources_claim_is_refused_naming_both():
    cfg = _cfg({"key": "{ns}/a", "topic": "/points"}, {"key": "{ns}/b", "topic": "/points"})
    with pytest.raises(BagError, match=r"/points: the topic is the clouds of 2 sources \(robot/a, robot/b\)"):
        route_clouds(cfg, ["/points"])


def test_no_topic_of_any_source_is_refused_saying_what_each_source_reads():
    cfg = _cfg({"key": "{ns}/front"}, {"key": "{ns}/rear"})
    with pytest.raises(BagError, match=r"robot/front \(/robot/front or /front\).*input\.clouds\[\]\.topic"):
        route_clouds(cfg, ["/velodyne_points", "/os_cloud_node/points"])


def test_the_chosen_topic_alone_is_routed():
    cfg = _cfg({"key": "{ns}/front"}, {"key": "{ns}/rear"})
    routes, _ = route_clouds(cfg, ["/front", "/rear"], chosen="/rear")
    assert list(routes) == ["/rear"]
