"""A bag written here with rosbags reads back into the same frames, in ROS 1 and ROS 2 form."""

from __future__ import annotations

import numpy as np
import pytest
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from online_trav.sources import SourceError, open_source
from online_trav.sources.rellis import quaternion_pose

H, W, N_FRAMES, N_POINTS = 24, 32, 4, 50
K = np.array([[30.0, 0, 16], [0, 30.0, 12], [0, 0, 1]])
Q_CAM = {"w": 0.5, "x": -0.5, "y": 0.5, "z": -0.5}  # optical camera: z forward = lidar x
T_LIDAR_CAM = {"x": 0.1, "y": -0.2, "z": 0.3}
TF_MESSAGE = "geometry_msgs/TransformStamped[] transforms"


def _messages(ts, rng):
    """(topic, msgtype, stamp_ns, message) in bag order, plus the expected frames."""
    Time, Header = ts.types["builtin_interfaces/msg/Time"], ts.types["std_msgs/msg/Header"]
    Image, Cloud = ts.types["sensor_msgs/msg/Image"], ts.types["sensor_msgs/msg/PointCloud2"]
    Field, Info = ts.types["sensor_msgs/msg/PointField"], ts.types["sensor_msgs/msg/CameraInfo"]
    TF, TFS = ts.types["tf2_msgs/msg/TFMessage"], ts.types["geometry_msgs/msg/TransformStamped"]
    Tr, V3 = ts.types["geometry_msgs/msg/Transform"], ts.types["geometry_msgs/msg/Vector3"]
    Quat = ts.types["geometry_msgs/msg/Quaternion"]
    ros1 = "seq" in Header.__dataclass_fields__

    def header(ns, frame_id):
        stamp = Time(sec=ns // 10**9, nanosec=ns % 10**9)
        return (
            Header(seq=0, stamp=stamp, frame_id=frame_id)
            if ros1
            else Header(stamp=stamp, frame_id=frame_id)
        )

    t0 = 1_700_000_000 * 10**9
    tf = TFS(
        header=header(t0, "lidar"),
        child_frame_id="camera",
        transform=Tr(translation=V3(**T_LIDAR_CAM), rotation=Quat(**Q_CAM)),
    )
    info_fields = dict(height=H, width=W, distortion_model="plumb_bob", binning_x=0, binning_y=0)
    roi = ts.types["sensor_msgs/msg/RegionOfInterest"](
        x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
    )
    mats = {
        "d": np.zeros(5),
        "k": K.ravel(),
        "r": np.eye(3).ravel(),
        "p": np.hstack([K, np.zeros((3, 1))]).ravel(),
    }
    info = Info(
        header=header(t0, "camera"),
        roi=roi,
        **info_fields,
        **{(k.upper() if ros1 else k): v for k, v in mats.items()},
    )
    msgs = [
        ("/tf_static", "tf2_msgs/msg/TFMessage", t0, TF(transforms=[tf])),
        ("/info", "sensor_msgs/msg/CameraInfo", t0, info),
    ]
    fields = [
        Field(name=n, offset=4 * i, datatype=7, count=1)
        for i, n in enumerate(["x", "y", "z", "intensity", "t"])
    ]
    expected = []
    for i in range(N_FRAMES):
        ns = t0 + i * 100_000_000
        image = rng.integers(0, 255, (H, W, 3), dtype=np.uint8)
        pts = rng.uniform(-10, 10, (N_POINTS, 5)).astype(np.float32)
        pts[:, 4] = np.linspace(0, 0.09, N_POINTS)
        msgs.append(
            (
                "/cloud",
                "sensor_msgs/msg/PointCloud2",
                ns + 5_000_000,
                Cloud(
                    header=header(ns, "lidar"),
                    height=1,
                    width=N_POINTS,
                    fields=fields,
                    is_bigendian=False,
                    point_step=20,
                    row_step=20 * N_POINTS,
                    data=pts.view(np.uint8).ravel(),
                    is_dense=True,
                ),
            )
        )
        msgs.append(
            (
                "/image",
                "sensor_msgs/msg/Image",
                ns,
                Image(
                    header=header(ns, "camera"),
                    height=H,
                    width=W,
                    encoding="rgb8",
                    is_bigendian=0,
                    step=3 * W,
                    data=image.ravel(),
                ),
            )
        )
        expected.append((i * 0.1, image, pts))
    return sorted(msgs, key=lambda m: m[2]), expected


def _write_bag(path, ros1: bool, rng):
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    if "tf2_msgs/msg/TFMessage" not in ts.types:  # ROS 1 store lacks it; define it as ROS does
        ts.register(get_types_from_msg(TF_MESSAGE, "tf2_msgs/msg/TFMessage"))
    msgs, expected = _messages(ts, rng)
    writer = Writer1(path) if ros1 else Writer2(path, version=9)
    serialize = ts.serialize_ros1 if ros1 else ts.serialize_cdr
    with writer:
        conns = {}
        for topic, msgtype, ns, msg in msgs:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=ts)
            writer.write(conns[topic], ns, serialize(msg, msgtype))
    return expected


@pytest.mark.parametrize("ros1", [True, False], ids=["ros1", "ros2"])
def test_bag_reads_back_into_the_same_frames(tmp_path, ros1):
    bag = tmp_path / ("drive.bag" if ros1 else "drive")
    expected = _write_bag(bag, ros1, np.random.default_rng(1))
    source = open_source(f"rosbag:{bag}?image=/image&points=/cloud&info=/info")
    frames = list(source)
    assert len(frames) == N_FRAMES and source.skipped.count == 0
    np.testing.assert_allclose(source.calibration.K, K)
    T_expected = np.linalg.inv(quaternion_pose(Q_CAM, T_LIDAR_CAM))
    np.testing.assert_allclose(source.calibration.T_cam_lidar, T_expected, atol=1e-9)
    for frame, (time, image, pts) in zip(frames, expected, strict=True):
        assert frame.time == pytest.approx(time, abs=1e-6)
        np.testing.assert_array_equal(frame.image, image)
        np.testing.assert_array_equal(frame.scan, pts[:, :4])
        np.testing.assert_allclose(frame.point_times, pts[:, 4] - pts[0, 4], atol=1e-6)
    stride = list(
        open_source(f"rosbag:{bag}?image=/image&points=/cloud&info=/info", start=1, stride=2)
    )
    assert [f.index for f in stride] == [1, 3]
    np.testing.assert_array_equal(stride[1].image, expected[3][1])


def test_unknown_topic_is_named(tmp_path):
    bag = tmp_path / "drive"
    _write_bag(bag, False, np.random.default_rng(2))
    with pytest.raises(SourceError, match="/camera.*topics: /cloud"):
        open_source(f"rosbag:{bag}?image=/camera&info=/info")
