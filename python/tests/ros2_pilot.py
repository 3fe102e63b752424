"""A stock ROS 2 node (rclpy on rmw_fastrtps_cpp) that flies one UAV of a run through the
bridge (`decswarm bridge ros2 --dds --fly I`): run by test_ros2_pilot.py inside its
network namespace.

    python ros2_pilot.py I SCENARIO_TOML MODE

Each tick it takes `/decswarm/uav_I/pilot/input` (std_msgs/Float64MultiArray: tick, the
UAV's x, y, v, heading, z, its goal's x, y, z, then six numbers a neighbour: id, x, y, v,
heading, z) and answers on `/decswarm/uav_I/pilot/control` with [tick, f, φ, climb]: the
pursuit of python/examples/pursuit.py (fly at the goal, slowing as it nears, turning away
from a neighbour closer than 15 m). MODE `bad` also answers tick 5 with a NaN, tick 6 with
an infinite bank, ticks 7–9 with a thrust 100 times the bound, and tick 10 not at all.
Prints `ready` once the bridge is matched both ways, then one JSON line a tick answered;
ends 3 s after the last input.
"""

from __future__ import annotations

import json
import math
import sys
import time
import tomllib

import rclpy
from std_msgs.msg import Float64MultiArray

from ros2_spin import spin


def main() -> None:
    me, path, mode = int(sys.argv[1]), sys.argv[2], sys.argv[3]
    with open(path, "rb") as f:
        kin = tomllib.load(f)["uav"]["kinematics"]
    dt = kin["dt"]
    g, v_max, v_turn_min, f_max = kin["g"], kin["v_max"], kin["v_turn_min"], kin["f_max"]
    rclpy.init()
    node = rclpy.create_node(f"decswarm_test_pilot_{me}")
    out = node.create_publisher(Float64MultiArray, f"/decswarm/uav_{me}/pilot/control", 10)
    last = [time.time()]

    def on_input(m: Float64MultiArray) -> None:
        last[0] = time.time()
        d = list(m.data)
        tick = int(d[0])
        x, y, v, heading = d[1], d[2], d[3], d[4]
        gx, gy = d[6], d[7]
        nbrs = [d[9 + 6 * j: 15 + 6 * j] for j in range((len(d) - 9) // 6)]
        dx, dy = gx - x, gy - y
        dist = math.hypot(dx, dy)
        bearing = math.atan2(dy, dx)
        near = min(nbrs, key=lambda n: math.hypot(n[1] - x, n[2] - y), default=None)
        if near is not None and math.hypot(near[1] - x, near[2] - y) < 15.0:
            away = math.atan2(y - near[2], x - near[1])
            bearing = math.atan2(math.sin(bearing) + math.sin(away), math.cos(bearing) + math.cos(away))
        turn = math.atan2(math.sin(bearing - heading), math.cos(bearing - heading))
        v_want = min(v_max, 0.5 * dist) * max(0.0, math.cos(turn))
        f = (v_want - v) / dt
        phi = math.atan2(max(v, v_turn_min) * turn / (2 * dt), g)
        if mode == "bad":
            if tick == 5:
                f = math.nan
            elif tick == 6:
                phi = math.inf
            elif tick in (7, 8, 9):
                f = 100 * f_max
            elif tick == 10:
                print(json.dumps({"tick": tick, "silent": True}), flush=True)
                return
        out.publish(Float64MultiArray(data=[float(tick), float(f), float(phi), 0.0]))
        print(json.dumps({"tick": tick, "f": f, "phi": phi, "neighbours": [int(n[0]) for n in nbrs]}), flush=True)

    node.create_subscription(Float64MultiArray, f"/decswarm/uav_{me}/pilot/input", on_input, 10)
    topic = f"/decswarm/uav_{me}/pilot/input"
    spin(node, lambda: out.get_subscription_count() > 0 and node.count_publishers(topic) > 0, last)
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
