"""A UAV flown from a stock ROS 2 node (rclpy on Fast DDS, ros2_pilot.py) through `decswarm
bridge ros2 --dds --fly 8`, in a run started with `--bridge-flies uav:8`: the other eight
fly NBO as processes. Inside a network namespace of the test's own, as test_ros2_dds.py's
tests (whose fixture this takes)."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from conftest import LAUNCH, binary
from test_ros2_dds import inside, netns, ros_env  # noqa: F401 (netns is a fixture)

HERE = Path(__file__).resolve().parent


def piloted(ns: str, tmp_path: Path, mode: str, *sets: str):
    domain = 1 + (os.getpid() + 57) % 200
    out = tmp_path / "run"
    run = inside(
        ns, binary(), "run", LAUNCH / "formation-circle.toml", "--out", out, "--run-id", "pilot",
        "--bridge-flies", "uav:8", *[a for s in sets for a in ("--set", s)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )
    first = run.stdout.readline().split()
    assert first[:1] == ["run"], (first, run.stderr.read() if run.poll() is not None else "")
    endpoint = first[3]
    while not (out / "scenario.toml").exists():
        time.sleep(0.05)
    lines = tmp_path / "pilot.jsonl"
    node = inside(ns, sys.executable, HERE / "ros2_pilot.py", "8", out / "scenario.toml", mode, env=ros_env(domain),
                  stdout=lines.open("w"), stderr=subprocess.PIPE)
    bridge = inside(
        ns, binary(), "bridge", "ros2", "--dds", "--fly", "8", "--run", "pilot", "--connect", endpoint,
        "--zenoh-config", out / "access" / "bridge.json5",
        env=ros_env(domain), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )
    _, err = run.communicate(timeout=300)
    assert run.returncode == 0, err
    _, berr = bridge.communicate(timeout=60)
    assert bridge.returncode == 0, berr
    _, nerr = node.communicate(timeout=60)
    assert node.returncode == 0, nerr
    summary = json.loads((out / "summary.json").read_text())
    with open(out / "ticks.csv", newline="") as f:
        rows = [r for r in csv.DictReader(f)]
    return summary, rows, [json.loads(x) for x in lines.read_text().splitlines()], berr


def test_an_rclpy_node_flies_one_uav_to_its_goal_while_eight_fly_nbo(netns, tmp_path):
    # Every UAV hears every other (not only those of its scope), so that the pilot's
    # neighbours are the eight others each tick.
    summary, rows, lines, berr = piloted(netns, tmp_path, "pursuit", 'net.state_scope="all"')
    assert summary["end_reason"] == "arrived" and summary["deaths"] == [], summary
    assert summary["deadline_misses"] == 0, summary
    answered = {m["tick"]: m for m in lines if "f" in m}
    assert set(answered) == set(range(summary["ticks"])), "the pilot answered every tick"
    # It heard the eight others each tick, as its link filter delivered them.
    assert all(sorted(m["neighbours"]) == [0, 1, 2, 3, 4, 5, 6, 7] for m in answered.values())
    # Its controls are the UAV's, as the world applied them (clamped to the bounds).
    mine = {int(r["tick"]): r for r in rows if r["agent"] == "uav-8"}
    for k, m in answered.items():
        f = max(-5.0, min(5.0, m["f"]))
        assert abs(float(mine[k]["f"]) - f) < 1e-5, (k, mine[k]["f"], m["f"])


def test_bad_controls_from_ros_are_dropped_counted_and_the_run_goes_on(netns, tmp_path):
    summary, rows, lines, berr = piloted(netns, tmp_path, "bad", "max_ticks=30", "formation.stop_on_arrival=false")
    assert (summary["ticks"], summary["end_reason"], summary["deaths"]) == (30, "max_ticks", []), summary
    # NaN and inf (ticks 5 and 6) are refused and counted; tick 10 goes unanswered: a miss.
    assert summary["decode_errors_by_process"].get("uav-8") == 2, summary["decode_errors_by_process"]
    assert summary["deadline_misses"] >= 1, summary
    mine = {int(r["tick"]): r for r in rows if r["agent"] == "uav-8"}
    for k in (7, 8, 9):
        assert float(mine[k]["f"]) == 5.0, f"a thrust 100 times the bound is the bound (tick {k})"


def test_a_run_refuses_to_hand_the_bridge_a_uav_it_cannot_fly(tmp_path):
    for launch, flies, why in [
        ("formation-circle", "uav:9", "uav-9, which is not an agent of this run"),
        ("formation-circle", "sensor:0", "--bridge-flies"),
        ("formation-circle-central", "uav:8", "decentralized control"),
        ("fusion-consensus", "uav:0", "--bridge-flies"),
    ]:
        p = subprocess.run([binary(), "run", LAUNCH / f"{launch}.toml", "--out", tmp_path / launch, "--bridge-flies", flies],
                           capture_output=True, text=True, timeout=60)
        assert p.returncode == 2 and why in p.stderr, (launch, flies, p.stderr)
