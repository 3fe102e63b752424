"""The loop the test's ROS 2 nodes share (ros2_goals.py, ros2_pilot.py)."""

from __future__ import annotations

import json
import time

import rclpy


def spin(node, matched, last: list, quiet: float = 3.0, each=None) -> None:
    """Spins `node` until `matched()`, then prints a `ready` line; ends `quiet` seconds after
    `last[0]` (the wall time of the last message heard), or after 120 s without a match
    (printing `never_ready`). `each(ready)` runs every round."""
    started, ready = time.time(), False
    while True:
        rclpy.spin_once(node, timeout_sec=0.01)
        if not ready and matched():
            ready = True
            last[0] = time.time()
            print(json.dumps({"ready": time.time() - started}), flush=True)
        if each is not None:
            each(ready)
        if ready and time.time() - last[0] > quiet:
            return
        if not ready and time.time() - started > 120:
            print(json.dumps({"never_ready": True}), flush=True)
            return
