"""The ROS 2 profile of deploy/ (no bridge) agrees with the service: its compose file mounts what
exists and turns ros2 on, and its Nav2 params read the topics the service publishes, with the
durability it offers."""

from __future__ import annotations

from pathlib import Path

from ruamel.yaml import YAML

from slopemap.config import load
from slopemap.ros2 import graph, plan

REPO = Path(__file__).resolve().parents[2]
DEPLOY = REPO / "deploy"


def _yaml(text: str) -> dict:
    return YAML(typ="safe", pure=True).load(text)


def _nav2_ros2_params() -> dict:
    text = (DEPLOY / "README.md").read_text(encoding="utf-8")
    section = text[text.index("## ROS 2 on rmw_zenoh"):]
    block = section[section.index("```yaml\n") + len("```yaml\n"):]
    return _yaml(block[:block.index("```")])


def test_the_ros2_compose_file_runs_rmw_zenohd_and_the_service_with_ros2_on():
    doc = _yaml((DEPLOY / "docker-compose.ros2.yml").read_text())
    services = doc["services"]
    assert set(services) == {"rmw_zenohd", "slopemap"}
    assert "ros2-bridge" not in services
    assert (DEPLOY / services["rmw_zenohd"]["build"]["dockerfile"]).is_file()
    assert "rmw_zenohd" in (DEPLOY / services["rmw_zenohd"]["build"]["dockerfile"]).read_text()
    env = services["slopemap"]["environment"]
    assert env["SLOPEMAP_ROS2__ENABLED"] == "true" and "ROS_DOMAIN_ID" in env
    for svc in services.values():
        assert svc["network_mode"] == "host"
        for vol in svc.get("volumes", []):
            assert (DEPLOY / vol.split(":")[0]).exists(), vol
    environ = {k: v.split(":-")[-1].rstrip("}") if v.startswith("${") else v for k, v in env.items()}
    cfg = load(file=str(DEPLOY / "slopemap.toml"), environ=environ).config
    assert cfg.ros2.enabled


def test_nav2_params_read_the_topics_the_service_publishes_with_its_durability():
    cfg = load(file=str(DEPLOY / "slopemap.toml"), environ={"SLOPEMAP_ROS2__ENABLED": "true"}).config
    the_plan = plan(cfg, [cfg.keys.resolved()["cloud"]],
                    outputs=["costmap", "grid_map", "speed_mask", "speed_filter_info"], environ={})
    params = _nav2_ros2_params()
    costmap = params["global_costmap"]["global_costmap"]["ros__parameters"]
    layer = costmap[costmap["plugins"][0]]
    assert layer["plugin"] == "nav2_costmap_2d::StaticLayer"
    assert layer["map_topic"] == the_plan.outputs["costmap"].topic == "/robot/slope_map/costmap"
    assert layer["map_subscribe_transient_local"] is the_plan.outputs["costmap"].qos.transient_local is True
    assert costmap["global_frame"] == cfg.input.map_frame and costmap["resolution"] == cfg.core.grid.resolution_m
    speed = costmap[costmap["filters"][0]]
    assert speed["filter_info_topic"] == the_plan.outputs["speed_filter_info"].topic
    assert the_plan.outputs["speed_filter_info"].qos == the_plan.outputs["speed_mask"].qos == graph.LATCHED
    assert params["controller_server"]["ros__parameters"]["speed_limit_topic"] == speed["speed_limit_topic"]
