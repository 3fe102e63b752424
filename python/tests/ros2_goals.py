"""A stock ROS 2 node (rclpy on rmw_fastrtps_cpp) that retargets the formation through the
bridge: run by test_ros2_dds.py inside its network namespace.

    python ros2_goals.py shift DX DY     # the goals it first hears, moved by (DX, DY)
    python ros2_goals.py bad             # five PoseArrays the run must refuse

Prints `ready` once the bridge subscribes to /decswarm/set_goals and publishes
/decswarm/goals; on the first goals it hears (the run's), publishes its own on
/decswarm/set_goals, prints them as JSON, and ends 3 s after the last message it heard.
"""

from __future__ import annotations

import json
import math
import sys
import time

import rclpy
from geometry_msgs.msg import Pose, PoseArray

from ros2_spin import spin


def poses(points) -> PoseArray:
    m = PoseArray()
    m.header.frame_id = "map"
    for x, y, z in points:
        p = Pose()
        p.position.x, p.position.y, p.position.z = float(x), float(y), float(z)
        p.orientation.w = 1.0
        m.poses.append(p)
    return m


def main() -> None:
    mode = sys.argv[1]
    rclpy.init()
    node = rclpy.create_node("decswarm_test_goals")
    pub = node.create_publisher(PoseArray, "/decswarm/set_goals", 10)
    heard: list = []
    last = [time.time()]

    def on_goals(m: PoseArray) -> None:
        last[0] = time.time()
        if not heard:
            heard.append([(p.position.x, p.position.y, p.position.z) for p in m.poses])

    node.create_subscription(PoseArray, "/decswarm/goals", on_goals, 10)
    sent = [False]

    def each(ready: bool) -> None:
        if not ready or not heard or sent[0]:
            return
        sent[0] = True
        goals = heard[0]
        if mode == "shift":
            dx, dy = float(sys.argv[2]), float(sys.argv[3])
            new = [(x + dx, y + dy, z) for x, y, z in goals]
            pub.publish(poses(new))
            print(json.dumps({"sent": new}), flush=True)
            return
        n = len(goals)
        cases = {
            "count": goals[:-1],
            "nan": [(math.nan, y, z) if i == 2 else (x, y, z) for i, (x, y, z) in enumerate(goals)],
            "inf": [(x, math.inf, z) if i == 0 else (x, y, z) for i, (x, y, z) in enumerate(goals)],
            "bound": [(2e6, y, z) if i == n - 1 else (x, y, z) for i, (x, y, z) in enumerate(goals)],
            "z": [(x, y, 30.0) for x, y, z in goals],
        }
        for name, points in cases.items():
            pub.publish(poses(points))
            print(json.dumps({"sent_bad": name}), flush=True)
            t = time.time()
            while time.time() - t < 0.1:
                rclpy.spin_once(node, timeout_sec=0.02)

    spin(node, lambda: pub.get_subscription_count() > 0 and node.count_publishers("/decswarm/goals") > 0, last, each=each)
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
