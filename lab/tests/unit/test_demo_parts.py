"""The demo's pure parts: acceptance checks, the table, strict JSON, progress lines, frames, flags."""

import json
import math
import types

import numpy as np
import pytest

from slopemap.cli import build_parser
from slopemap.cli.flags import load_from_args
from slopemap_lab.demo import report
from slopemap.client.status import StatusWatch
from slopemap_lab.demo.participants import serve_flags
from slopemap.config import load, parse_set
from slopemap_lab.demo.scene_run import (DEMO_SCENES, LOOP_SCENES, RAW_SCENES, check_user_sets, frame_count, live_hint,
                                         parse_scenes)
from slopemap_lab.sim.drive import Drive
from slopemap_lab.sim.lidar import LidarOptions
from slopemap_lab.sim.scenes import get_scene, plane


def scene(**kw):
    base = {"true_lethal_m2": 100.0, "canopy_m2": 50.0, "lethal_recall": 0.955, "lethal_recall_filter_off": 0.96,
            "lethal_iou": 0.9, "false_lethal_veg_m2": 0.0, "false_lethal_veg_off_m2": 0.0}
    base.update(kw)
    return base


def veg(**kw):
    return scene(true_lethal_m2=0.0, lethal_recall=math.nan, lethal_recall_filter_off=math.nan, **kw)


def by_status(checks):
    return {c.name.split(":")[0]: c.status for c in checks}


def test_all_checks_pass_on_good_figures():
    checks = report.acceptance({"vegetation": veg(false_lethal_veg_m2=5.0, false_lethal_veg_off_m2=100.0),
                           "slopes": scene(), "berms": scene()})
    assert [c.status for c in checks] == ["PASS", "PASS", "PASS", "PASS"]
    assert not any(c.failed for c in checks)
    assert checks[0].value == pytest.approx(0.95)


def test_each_limit_fails_just_past_it():
    checks = report.acceptance({"vegetation": veg(false_lethal_veg_m2=5.1, false_lethal_veg_off_m2=100.0),
                           "slopes": scene(lethal_recall=0.9395, lethal_recall_filter_off=0.95),  # 1.1 % lost
                           "berms": scene(lethal_iou=0.849)})
    assert by_status(checks) == {"vegetation": "FAIL", "slopes": "FAIL", "berms": "FAIL"}


def test_recall_loss_is_relative_and_a_gain_is_no_loss():
    assert report.recall_loss(0.9, 1.0) == pytest.approx(0.1)
    assert report.recall_loss(0.5, 0.5) == 0.0
    assert math.isnan(report.recall_loss(0.5, 0.0))
    checks = report.acceptance({"berms": scene(lethal_recall=0.97, lethal_recall_filter_off=0.96)})
    assert [c.status for c in checks if c.name.startswith("berms: filter")] == ["PASS"]


def test_scenes_not_run_are_skipped_and_others_are_only_reported():
    checks = report.acceptance({"street": scene(canopy_m2=0.0),
                           "ridge": scene(lethal_recall=0.5, lethal_recall_filter_off=1.0)})
    status = by_status(checks)
    assert status["vegetation"] == "SKIP" and status["berms"] == "SKIP"
    assert status["recall"] == "SKIP"
    assert status["ridge"] == "INFO"  # a scene without the checked vegetation: reported, never failing
    assert not any(c.failed for c in checks)


def test_the_papers_rule_is_reported_beside_the_services():
    checks = report.acceptance({"cluttered": scene(lethal_recall_paper_filter=0.912)})
    line = next(c.line() for c in checks if c.name.startswith("cluttered"))
    assert "PASS" in line and "the paper's rule 0.912 (loss 5.0%)" in line


def test_a_vegetation_scene_with_nothing_to_remove_fails():
    checks = report.acceptance({"vegetation": veg(false_lethal_veg_off_m2=0.0)})
    assert by_status(checks)["vegetation"] == "FAIL"


def test_a_recall_scene_with_too_little_lethal_is_skipped():
    checks = report.acceptance({"slopes": scene(true_lethal_m2=1.0), "berms": scene()})
    assert [c.status for c in checks if c.name.startswith("slopes")] == ["SKIP"]


def test_table_has_a_row_per_scene_and_dashes_for_unknowns():
    text = report.table({"ridge": scene(frames=16, slope_rmse_deg=0.5, dir_err_median_deg=math.nan)})
    lines = text.splitlines()
    assert lines[0].startswith("scene") and set(lines[1]) <= {"-", " "}
    assert lines[2].split()[:3] == ["ridge", "16", "0.50"]
    assert lines[2].split()[3] == "-"


def test_json_safe_is_strict_json():
    obj = report.json_safe({"a": math.nan, "b": [math.inf, (1, 2.5)], "c": np.float32(0.5), "d": None})
    assert json.loads(json.dumps(obj, allow_nan=False)) == {"a": None, "b": [None, [1, 2.5]], "c": 0.5, "d": None}


def test_frame_count_matches_the_drive():
    drive = Drive(plane(5.0), lidar=LidarOptions(rings=2, azimuth_step_deg=30.0), lidar_rate_hz=5.0)
    assert frame_count(1.0, 5.0) == 6 == sum(1 for _ in drive.frames(1.0))
    assert frame_count(0.0, 5.0) == 1


def test_scene_names():
    assert parse_scenes("all") == [*DEMO_SCENES, *RAW_SCENES, *LOOP_SCENES]
    assert parse_scenes("test6,hillside") == ["test6", "hillside"]
    assert parse_scenes("ridge, berms,ridge") == ["ridge", "berms"]
    with pytest.raises(ValueError, match="unknown scene 'moon'"):
        parse_scenes("moon")
    with pytest.raises(ValueError, match="empty"):
        parse_scenes(" , ")


def test_the_demo_owns_zenoh_and_keys():
    check_user_sets(["core.lethal.lethal_slope_deg=20"])
    for item in ("zenoh.mode=client", "keys.ns=x"):
        with pytest.raises(ValueError, match="sets zenoh"):
            check_user_sets([item])


def test_serve_flags_load_as_a_loopback_peer_without_multicast():
    flags = serve_flags("demo/ridge", 7999, ["core.lethal.lethal_slope_deg=20"], None, 0.05)
    cfg = load_from_args(build_parser().parse_args(["serve", *flags])).config
    assert cfg.zenoh.overrides == {"scouting/multicast/enabled": False}
    assert cfg.zenoh.listen == ["tcp/127.0.0.1:7999"] and cfg.keys.ns == "demo/ridge"
    assert cfg.core.lethal.lethal_slope_deg == 20 and cfg.publish.status_period_s == 0.05


def test_status_watch_counts_every_way_a_cloud_is_handled():
    status = types.SimpleNamespace(counters={"clouds_processed": 3, "clouds_dropped_overload": 1,
                                             "clouds_rejected_no_pose": 2, "clouds_received": 9,
                                             "poses_received": 40})
    assert StatusWatch.handled(status) == 6
    watch = StatusWatch()
    watch.latest = status
    assert watch.wait_handled(6, 0.01, poses=40) is status
    assert watch.wait_handled(7, 0.01) is None
    assert watch.wait_handled(6, 0.01, poses=41) is None


def test_the_demo_bag_holds_sensor_frame_clouds_odometry_and_the_sensor_mounting(tmp_path):
    from slopemap import wire
    from slopemap.bag import ODOMETRY, POINTCLOUD2, TF_MESSAGE, messages, open_bag
    from slopemap_lab.demo.bag import SENSOR_FRAME, START_NS, write_scene_bag

    lidar = LidarOptions(rings=4, azimuth_step_deg=10.0)
    counts = write_scene_bag(tmp_path / "drive", Drive(get_scene("berms"), lidar=lidar, lidar_rate_hz=5.0),
                             seconds=0.4)
    assert counts == {"/tf_static": 1, "/odom": 3, "/points_ground": 3}
    reader = open_bag(tmp_path / "drive")
    try:
        got = [(conn.topic, conn.msgtype, raw) for conn, _, raw in messages(reader, reader.connections)]
    finally:
        reader.close()
    assert {(t, m) for t, m, _ in got} == {("/tf_static", TF_MESSAGE), ("/odom", ODOMETRY),
                                           ("/points_ground", POINTCLOUD2)}
    clouds = [wire.decode_cloud(raw, "application/cdr") for t, _, raw in got if t == "/points_ground"]
    assert {c.frame_id for c in clouds} == {SENSOR_FRAME}
    assert [c.stamp_ns for c in clouds] == [START_NS, START_NS + 200_000_000, START_NS + 400_000_000]


def _raw_metrics(**kw) -> dict:
    m = {"frames": 67, "raw_vs_labels_slope_rmse_deg": 0.08, "raw_vs_labels_slope_rmse_far_deg": 0.06,
         "raw_vs_labels_lethal_iou": 0.992, "terrain_slope_rmse_deg_raw": 0.79, "terrain_slope_rmse_deg_labels": 0.78,
         "object_cells_seen": 348, "object_cells_obstacle": 348, "object_cells_lethal_slope": 0,
         "object_cells_free": 0}
    return {**m, **kw}


def test_raw_cloud_goals_are_checked_and_tabled():
    checks = report.raw_checks({"street_objects": _raw_metrics()})
    assert [c.status for c in checks] == ["PASS", "PASS", "PASS"]
    assert "0.08 deg" in checks[0].detail and "terrain 0.79 deg" in checks[0].detail
    assert "348 obstacles" in checks[2].detail
    table = report.raw_table({"street_objects": _raw_metrics()}).splitlines()
    assert table[0].startswith("scene") and table[2].split()[:3] == ["street_objects", "67", "0.08"]


@pytest.mark.parametrize("kw, failing", [
    ({"raw_vs_labels_slope_rmse_deg": 0.25}, 0), ({"raw_vs_labels_lethal_iou": 0.96}, 1),
    ({"object_cells_free": 1}, 2), ({"object_cells_lethal_slope": 2}, 2), ({"object_cells_seen": 0}, 2),
    ({"raw_vs_labels_slope_rmse_deg": None}, 0),
])
def test_a_raw_cloud_goal_missed_fails_its_check_alone(kw, failing):
    checks = report.raw_checks({"street_objects": _raw_metrics(**kw)})
    assert [c.failed for c in checks] == [k == failing for k in range(3)]


def test_a_scenes_live_hint_names_its_picture_and_commands_that_outlive_it(tmp_path):
    hint = live_hint("berms [3/6]", "berms", tmp_path / "berms.png", 1.9)
    assert "--connect" not in hint and str(tmp_path / "berms.png") in hint
    assert "`slopemap demo --scenes berms --bag berms-drive`" in hint and "`slopemap view`" in hint
    assert "`slopemap replay berms-drive --publish`" in hint


def test_the_live_hints_service_places_the_demo_bags_clouds(tmp_path):
    # The extrinsic the hint gives `serve` is the one `demo --bag` writes to /tf_static.
    from slopemap.recording.opened import open_for_replay
    from slopemap_lab.demo.bag import SENSOR_FRAME, write_scene_bag

    lidar = LidarOptions(rings=4, azimuth_step_deg=10.0)
    hint = live_hint("berms", "berms", tmp_path / "berms.png", lidar.mount_height_m)
    serve = hint.split("`slopemap serve --set '")[1].split("'`")[0]
    key, value = serve.split("=", 1)
    cfg = load(flags=dict([parse_set(f"{key}={value}")]))
    write_scene_bag(tmp_path / "drive", Drive(get_scene("berms"), lidar=lidar), seconds=0.2)
    with open_for_replay(tmp_path / "drive", load().config) as source:
        bag_sensor = source.extrinsics[SENSOR_FRAME]
    assert cfg.config.input.extrinsics[SENSOR_FRAME].translation == pytest.approx(tuple(bag_sensor.position))


def test_the_raw_cloud_run_configures_the_sensors_extrinsic_tilt_included(tmp_path):
    from slopemap.config.loading import parse_set, validate
    from slopemap_lab.demo.raw_run import SENSOR_FRAME, RawRun
    from slopemap_lab.demo.scene_run import Options

    lidar = LidarOptions(mount_height_m=0.7, mount_pitch_deg=19.0)
    opts = Options(seconds=1.0, speed_mps=3.0, rate_hz=10.0, pose_rate_hz=50.0, lidar=lidar, cdr=False,
                   radius_m=30.0, seed=0, scale=2, startup_timeout_s=10.0, config_file=None, user_sets=[],
                   out=tmp_path)
    run = RawRun("street_objects", opts, None, "raw")
    key, clouds = parse_set(run.run_sets[0])
    assert key == "input.clouds"
    cfg = validate({"input": {"clouds": clouds}})
    source = cfg.input.clouds[0]
    assert source.kind == "raw" and source.frame == SENSOR_FRAME
    assert source.extrinsic.translation == pytest.approx(lidar.extrinsic.position)
    assert source.extrinsic.rotation == pytest.approx(lidar.extrinsic.orientation)


def test_a_raw_scenes_live_hint_serves_and_replays_with_the_bags_own_configuration(tmp_path):
    hint = live_hint("forest", "forest", tmp_path / "forest.png", 0.7, raw=True)
    assert "`slopemap serve --config forest-drive.toml`" in hint
    assert "`slopemap replay forest-drive --publish --config forest-drive.toml`" in hint


def test_a_raw_scenes_bag_configuration_routes_its_scans_to_a_raw_source_with_the_tilted_mount(tmp_path):
    import tomllib

    from slopemap.config import validate
    from slopemap.recording.routes import route_clouds
    from slopemap_lab.demo.raw_run import BAG_TOPIC, SETUPS, bag_config_toml

    cfg = validate(tomllib.loads(bag_config_toml("forest_tilted")))
    routes, notes = route_clouds(cfg, [BAG_TOPIC, "/camera/points"])
    source = routes[BAG_TOPIC]
    assert source.kind == "raw" and source.key == "robot/lidar" and notes
    want = SETUPS["forest_tilted"].lidar.extrinsic
    assert source.extrinsic.orientation == pytest.approx(want.orientation)
    assert cfg.input.ground_segmentation.obstacle_max_m == 1.5 and cfg.core.obstacles.enabled
