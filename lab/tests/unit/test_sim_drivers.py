"""Real drivers' PointCloud2 layouts: the service's decoder reads their x, y, z; bags of raw scans."""

import numpy as np
import pytest

from slopemap import wire
from slopemap.core.pose import Pose, compose, transform_points
from slopemap.wire import cdr
from slopemap_lab.sim.bag import sensor_bag_layout, write_sensor_bag
from slopemap_lab.sim.drive import Drive
from slopemap_lab.sim.drivers import LAYOUTS, driver_points, encode_driver_cloud_cdr, get_layout
from slopemap_lab.sim.lidar import WILD, LidarOptions
from slopemap_lab.sim.organized import organized_frames, organized_scan
from slopemap_lab.sim.scenes import plane

OPTS = LidarOptions(rings=16, fov_min_deg=-25.0, fov_max_deg=15.0, azimuth_step_deg=6.0, sweep_s=0.1,
                    mount_pitch_deg=19.0, mount_height_m=0.7, dropout=0.05, wild_points_per_cloud=3)
SCENE = plane(8.0, 30.0, half_extent_m=30.0)
STAMP_NS = 1_704_067_200 * 10**9 + 123_456_789


def _cloud(no_return="nan"):
    return organized_scan(SCENE, Pose(STAMP_NS, (0.0, 0.0, 0.0)), OPTS, np.random.default_rng(2), wild=True,
                          no_return=no_return)


def _expected_xyz(cloud, name):
    lay = get_layout(name)
    rows = slice(None, None, -1) if lay.top_first else slice(None)
    xyz, valid = cloud.xyz[rows].copy(), cloud.valid[rows]
    if not lay.organized:
        return xyz[valid]
    xyz[~valid] = 0.0 if lay.no_return == "zero" else np.nan
    return xyz.reshape(-1, 3)


@pytest.mark.parametrize("name", sorted(LAYOUTS))
def test_each_layout_decodes_to_the_same_xyz_through_the_services_decoder(name):
    cloud = _cloud()
    payload = encode_driver_cloud_cdr(cloud, name)
    got = wire.decode_cloud(payload, wire.ENCODING_CDR)
    assert got.stamp_ns == STAMP_NS and got.frame_id == LAYOUTS[name].frame_id
    assert got.xyz.dtype == np.float32
    np.testing.assert_array_equal(got.xyz, _expected_xyz(cloud, name))
    assert got.roughness is None  # a driver sends no roughness


@pytest.mark.parametrize("name, step, organized", [("ouster", 48, True), ("velodyne", 22, False),
                                                   ("velodyne_organized", 22, True), ("hesai", 26, False)])
def test_each_layouts_message_has_the_drivers_shape_and_fields(name, step, organized):
    cloud = _cloud()
    msg = cdr.deserialize(encode_driver_cloud_cdr(cloud, name), cdr.POINTCLOUD2)
    assert msg.point_step == step and msg.row_step == step * msg.width
    if organized:
        assert (msg.height, msg.width) == cloud.shape and not msg.is_dense
    else:
        assert msg.height == 1 and msg.width == cloud.valid.sum() and msg.is_dense
    names = [f.name for f in msg.fields]
    assert names[:3] == ["x", "y", "z"] and "ring" in names and "intensity" in names


def test_the_ouster_layout_carries_ns_times_mm_ranges_zero_no_returns_and_rings_from_the_top():
    cloud = _cloud(no_return="zero")
    pts = driver_points(cloud, "ouster")
    assert pts.dtype.itemsize == 48 and pts.shape == cloud.shape
    np.testing.assert_array_equal(pts["t"], cloud.time_offset_ns[::-1])
    np.testing.assert_array_equal(pts["ring"][:, 0], np.arange(cloud.shape[0]))
    valid = cloud.valid[::-1]
    np.testing.assert_allclose(pts["range"][valid], cloud.range_m[::-1][valid] * 1e3, atol=0.51)
    assert (pts["range"][~valid] == 0).all() and (pts["x"][~valid] == 0).all()
    # Row 0 is the top beam: in the sensor frame its returns point higher than any later row's.
    tame = valid & (cloud.kind[::-1] != WILD)
    sin_elev = np.where(tame, pts["z"] / np.maximum(pts["range"] * 1e-3, 1e-6), np.nan)
    rows = np.flatnonzero(tame.any(axis=1))
    assert np.all(np.diff(np.nanmean(sin_elev[rows], axis=1)) < 0)


def test_the_velodyne_and_hesai_layouts_carry_relative_and_absolute_times():
    cloud = _cloud()
    vel, hes = driver_points(cloud, "velodyne")[0], driver_points(cloud, "hesai")[0]
    t_ns = cloud.time_offset_ns[cloud.valid].astype(np.int64)
    np.testing.assert_allclose(vel["time"], t_ns * 1e-9, atol=1e-9)
    np.testing.assert_allclose(hes["timestamp"], (STAMP_NS + t_ns) * 1e-9, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(vel["ring"], cloud.ring[cloud.valid])
    assert vel["time"].max() < 0.1 and np.isfinite(vel["x"]).all()
    org = driver_points(cloud, "velodyne_organized")
    np.testing.assert_array_equal(np.isnan(org["x"]), ~cloud.valid)


def test_a_sensor_bag_holds_the_extrinsic_odometry_and_clouds_that_place_on_the_ground(tmp_path):
    from slopemap.bag import TF_STATIC_TOPIC, messages, open_bag, read_tf_tree

    opts = LidarOptions(rings=16, fov_min_deg=-25.0, fov_max_deg=15.0, azimuth_step_deg=6.0,
                        mount_pitch_deg=19.0, mount_height_m=0.7, range_noise_m=0.0)
    drive = Drive(SCENE, lidar=opts, start_ns=STAMP_NS)
    frames = list(organized_frames(drive, 0.2, no_return="zero"))
    path = tmp_path / "raw.mcap"
    layout = sensor_bag_layout(opts.extrinsic, "ouster")
    counts = write_sensor_bag(path, frames, layout, "ouster")
    assert counts == {TF_STATIC_TOPIC: 1, "/odom": 3, "/ouster/points": 3}
    reader = open_bag(path)
    try:
        static = [c for c in reader.connections if c.topic == TF_STATIC_TOPIC]
        ext = read_tf_tree(reader, static).static_extrinsics("base_link")["os_sensor"]
        np.testing.assert_allclose(ext.position, opts.extrinsic.position, atol=1e-12)
        np.testing.assert_allclose(ext.orientation, opts.extrinsic.orientation, atol=1e-12)
        clouds = [c for c in reader.connections if c.topic == "/ouster/points"]
        for (conn, _, raw), f in zip(messages(reader, clouds), frames):
            got = wire.decode_cloud(raw, wire.ENCODING_CDR)
            assert got.stamp_ns == f.stamp_ns and got.frame_id == "os_sensor"
            keep = ~(got.xyz == 0).all(axis=1)
            placed = transform_points(got.xyz[keep], compose(f.pose, ext))
            resid = placed[:, 2] - SCENE.ground(placed[:, 0], placed[:, 1])
            assert keep.sum() > 200 and np.max(np.abs(resid)) < 0.01
    finally:
        reader.close()


def test_a_sensor_bag_needs_a_sensor_frame_and_layouts_are_named():
    with pytest.raises(ValueError, match="layout"):
        write_sensor_bag("unused.mcap", [], sensor_bag_layout(OPTS.extrinsic, cloud_frame="base_link"))
    with pytest.raises(ValueError, match="ouster"):
        get_layout("livox")
