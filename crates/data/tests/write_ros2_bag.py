#!/usr/bin/env python3
"""Writes ROS 2 bags (MCAP, CDR) with the official mcap-ros2-support writer,
an implementation independent of grip's, for crates/data/tests/ros2_bag.rs.

    python3 write_ros2_bag.py OUT_DIR

writes into OUT_DIR:

- circle_twist.mcap: a robot driving a circle (0.5 m/s, 0.25 rad/s, radius
  2 m) for 40 s: nav_msgs/msg/Odometry on /odom at 50 Hz,
  geometry_msgs/msg/Twist on /cmd_vel at 10 Hz, and std_msgs/msg/String on
  /status (not robot data). zstd chunks.
- circle_stamped.mcap: the same drive with geometry_msgs/msg/TwistStamped on
  /cmd_vel, and two odometry topics (/odometry/filtered and /wheel/odom, as
  a Jackal records), so a reader must be told which. Uncompressed chunks.
- expected.json: every value written, per bag and topic, for the test to
  compare with (stamps as integer sec / nanosec / nanoseconds).

Message definitions are given in ROS 2's concatenated form (the type's own
.msg, then each dependency after a line of 80 '=' and `MSG: pkg/Type`), as
rosbag2 stores them.
"""

import json
import math
import os
import sys

try:
    from mcap.writer import CompressionType
    from mcap_ros2.writer import Writer
except ImportError as e:  # the test reports this, and how to fix it
    sys.stderr.write(
        f"write_ros2_bag.py needs the mcap-ros2-support Python package ({e}): "
        "pip install mcap-ros2-support==0.6.0\n"
    )
    sys.exit(3)

SEP = "=" * 80

TIME = """int32 sec
uint32 nanosec"""

HEADER = """# Standard metadata for higher-level stamped data types.
builtin_interfaces/Time stamp
string frame_id"""

VECTOR3 = """float64 x
float64 y
float64 z"""

POINT = """float64 x
float64 y
float64 z"""

QUATERNION = """float64 x 0
float64 y 0
float64 z 0
float64 w 1"""

POSE = """Point position
Quaternion orientation"""

POSE_WITH_COVARIANCE = """Pose pose
# Row-major 6x6 covariance (x, y, z, rotation about X, Y, Z).
float64[36] covariance"""

TWIST = """# Velocity in free space broken into its linear and angular parts.
Vector3  linear
Vector3  angular"""

TWIST_WITH_COVARIANCE = """Twist twist
float64[36] covariance"""

ODOMETRY = """# An estimate of a position and velocity in free space.
# The pose is in header.frame_id, the twist in child_frame_id.
std_msgs/Header header
string child_frame_id
geometry_msgs/PoseWithCovariance pose
geometry_msgs/TwistWithCovariance twist"""

TWIST_STAMPED = """# A twist with reference coordinate frame and timestamp
std_msgs/Header header
Twist twist"""

STRING = "string data"


def concatenated(main, deps):
    parts = [main]
    for name, text in deps:
        parts.append(f"{SEP}\nMSG: {name}\n{text}")
    return "\n".join(parts) + "\n"


ODOMETRY_DEF = concatenated(
    ODOMETRY,
    [
        ("std_msgs/Header", HEADER),
        ("builtin_interfaces/Time", TIME),
        ("geometry_msgs/PoseWithCovariance", POSE_WITH_COVARIANCE),
        ("geometry_msgs/Pose", POSE),
        ("geometry_msgs/Point", POINT),
        ("geometry_msgs/Quaternion", QUATERNION),
        ("geometry_msgs/TwistWithCovariance", TWIST_WITH_COVARIANCE),
        ("geometry_msgs/Twist", TWIST),
        ("geometry_msgs/Vector3", VECTOR3),
    ],
)
TWIST_DEF = concatenated(TWIST, [("geometry_msgs/Vector3", VECTOR3)])
TWIST_STAMPED_DEF = concatenated(
    TWIST_STAMPED,
    [
        ("std_msgs/Header", HEADER),
        ("builtin_interfaces/Time", TIME),
        ("geometry_msgs/Twist", TWIST),
        ("geometry_msgs/Vector3", VECTOR3),
    ],
)

START_NS = 1_700_000_000_250_000_000  # a wall-clock start, as a real bag has
ODOM_PERIOD_NS = 20_000_000  # 50 Hz
CMD_PERIOD_NS = 100_000_000  # 10 Hz
DURATION_NS = 40_000_000_000
V, W = 0.5, 0.25  # m/s, rad/s: radius 2 m, yaw wraps past pi at t = 4 pi s
SLIP = 0.01  # lateral body velocity, so vy is checked too


def stamp(ns):
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


def wrap(a):
    return math.atan2(math.sin(a), math.cos(a))


def odometry(ns, frame, child, offset):
    t = (ns - START_NS) * 1e-9
    heading = W * t
    r = V / W
    x = r * math.sin(heading) + offset
    y = r * (1.0 - math.cos(heading))
    yaw = wrap(heading)
    q = {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2.0), "w": math.cos(yaw / 2.0)}
    # Non-zero covariances and unused components, so a misread offset shows.
    pose_cov = [0.001 * (i + 1) for i in range(36)]
    twist_cov = [-0.002 * (i + 1) for i in range(36)]
    msg = {
        "header": {"stamp": stamp(ns), "frame_id": frame},
        "child_frame_id": child,
        "pose": {
            "pose": {"position": {"x": x, "y": y, "z": 0.125}, "orientation": q},
            "covariance": pose_cov,
        },
        "twist": {
            "twist": {
                "linear": {"x": V, "y": SLIP, "z": -0.03},
                "angular": {"x": 0.02, "y": -0.04, "z": W},
            },
            "covariance": twist_cov,
        },
    }
    expected = {
        **stamp(ns),
        "x": x,
        "y": y,
        "yaw": yaw,
        "quaternion": [q["x"], q["y"], q["z"], q["w"]],
        "vx": V,
        "vy": SLIP,
        "wz": W,
    }
    return msg, expected


def command(i):
    # A speed step halfway, so commands are not all alike.
    linear = V if i < 200 else 0.75
    return {"linear": {"x": linear, "y": 0.07, "z": 0.0}, "angular": {"x": 0.3, "y": 0.0, "z": W}}


def write(path, stamped, compression):
    out = {"topics": {}}
    with open(path, "wb") as f:
        writer = Writer(f, compression=compression)
        odom_schema = writer.register_msgdef("nav_msgs/msg/Odometry", ODOMETRY_DEF)
        if stamped:
            cmd_schema = writer.register_msgdef("geometry_msgs/msg/TwistStamped", TWIST_STAMPED_DEF)
            # Frame names of other lengths, so the CDR string padding differs.
            odom_topics = [("/odometry/filtered", 0.0, "map", "base_footprint"), ("/wheel/odom", 0.5, "odom", "base_link")]
        else:
            cmd_schema = writer.register_msgdef("geometry_msgs/msg/Twist", TWIST_DEF)
            status_schema = writer.register_msgdef("std_msgs/msg/String", STRING)
            odom_topics = [("/odom", 0.0, "odom", "base_link")]
        for topic, *_ in odom_topics:
            out["topics"][topic] = []
        out["topics"]["/cmd_vel"] = []
        # Messages in time order, as rosbag2 receives them.
        events = []
        for ns in range(START_NS, START_NS + DURATION_NS, ODOM_PERIOD_NS):
            events.append((ns, "odom"))
        for i, ns in enumerate(range(START_NS - 50_000_000, START_NS + DURATION_NS, CMD_PERIOD_NS)):
            events.append((ns, ("cmd", i)))
        events.sort(key=lambda e: (e[0], 0 if e[1] != "odom" else 1))
        seq = 0
        for ns, what in events:
            seq += 1
            if what == "odom":
                for topic, offset, frame, child in odom_topics:
                    msg, expected = odometry(ns, frame, child, offset)
                    log_time = ns + 1_500_000  # received 1.5 ms after its stamp
                    writer.write_message(topic, odom_schema, msg, log_time=log_time, sequence=seq)
                    expected["log_time"] = log_time
                    out["topics"][topic].append(expected)
                if not stamped and (ns - START_NS) % 1_000_000_000 == 0:
                    writer.write_message("/status", status_schema, {"data": "driving"}, log_time=ns, sequence=seq)
            else:
                twist = command(what[1])
                if stamped:
                    msg = {"header": {"stamp": stamp(ns), "frame_id": "base_link"}, "twist": twist}
                    log_time = ns + 2_000_000
                else:
                    msg = twist
                    log_time = ns
                writer.write_message("/cmd_vel", cmd_schema, msg, log_time=log_time, sequence=seq)
                out["topics"]["/cmd_vel"].append(
                    {**stamp(ns), "log_time": log_time, "linear": twist["linear"]["x"], "angular": twist["angular"]["z"]}
                )
        writer.finish()
    return out


def main():
    if len(sys.argv) != 2:
        sys.stderr.write("usage: write_ros2_bag.py OUT_DIR\n")
        sys.exit(2)
    out_dir = sys.argv[1]
    os.makedirs(out_dir, exist_ok=True)
    import mcap_ros2

    expected = {"writer": f"mcap-ros2-support {mcap_ros2.__version__}", "bags": {}}
    expected["bags"]["circle_twist.mcap"] = write(
        os.path.join(out_dir, "circle_twist.mcap"), stamped=False, compression=CompressionType.ZSTD
    )
    expected["bags"]["circle_stamped.mcap"] = write(
        os.path.join(out_dir, "circle_stamped.mcap"), stamped=True, compression=CompressionType.NONE
    )
    with open(os.path.join(out_dir, "expected.json"), "w") as f:
        json.dump(expected, f)


if __name__ == "__main__":
    main()
