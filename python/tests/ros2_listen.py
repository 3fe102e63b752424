"""A stock ROS 2 node (rclpy on rmw_fastrtps_cpp, the PyPI wheels) that listens to the
bridge: run by test_ros2_dds.py inside a network namespace of its own.

    python ros2_listen.py UAVS QOS SECONDS

Subscribes to /decswarm/uav_<i>/odom for i < UAVS and to /decswarm/goals with one QoS:
rclpy's default (`default`: reliable, keep last 10), `qos_profile_sensor_data` (`sensor`:
best effort, keep last 5), or reliable with a history of 1000 (`deep`). Prints a `ready`
line once every topic has a publisher, then one JSON line per message received, with the
wall time it arrived; ends SECONDS after the last message (or 120 s without a publisher).
The domain is ROS_DOMAIN_ID's, as for every ROS 2 node.
"""

from __future__ import annotations

import json
import sys
import time

import rclpy
from geometry_msgs.msg import PoseArray
from nav_msgs.msg import Odometry
from rclpy.qos import QoSProfile, qos_profile_sensor_data


def main() -> None:
    uavs, profile, quiet = int(sys.argv[1]), sys.argv[2], float(sys.argv[3])
    qos = {"sensor": qos_profile_sensor_data, "deep": QoSProfile(depth=1000)}.get(profile, QoSProfile(depth=10))
    rclpy.init()
    node = rclpy.create_node("decswarm_test_listener")
    out = sys.stdout
    last = [time.time()]

    def odom(i: int):
        def cb(m: Odometry) -> None:
            now = time.time()
            last[0] = now
            p = m.pose.pose.position
            out.write(json.dumps({
                "topic": f"/decswarm/uav_{i}/odom", "wall": now,
                "sec": m.header.stamp.sec, "nanosec": m.header.stamp.nanosec,
                "frame": m.header.frame_id, "child": m.child_frame_id,
                "x": p.x, "y": p.y, "z": p.z,
                "qz": m.pose.pose.orientation.z, "qw": m.pose.pose.orientation.w,
                "v": m.twist.twist.linear.x,
            }) + "\n")
        return cb

    def goals(m: PoseArray) -> None:
        now = time.time()
        last[0] = now
        out.write(json.dumps({
            "topic": "/decswarm/goals", "wall": now, "sec": m.header.stamp.sec, "nanosec": m.header.stamp.nanosec,
            "frame": m.header.frame_id, "goals": [[g.position.x, g.position.y] for g in m.poses],
        }) + "\n")

    topics = [f"/decswarm/uav_{i}/odom" for i in range(uavs)]
    subs = [node.create_subscription(Odometry, t, odom(i), qos) for i, t in enumerate(topics)]
    subs.append(node.create_subscription(PoseArray, "/decswarm/goals", goals, qos))
    started = time.time()
    ready = False
    while True:
        rclpy.spin_once(node, timeout_sec=0.005)
        if not ready and all(node.count_publishers(t) > 0 for t in [*topics, "/decswarm/goals"]):
            ready = True
            last[0] = time.time()
            out.write(json.dumps({"ready": time.time() - started}) + "\n")
            out.flush()
        if ready and time.time() - last[0] > quiet:
            break
        if not ready and time.time() - started > 120:
            out.write(json.dumps({"never_ready": True}) + "\n")
            break
    out.flush()
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
