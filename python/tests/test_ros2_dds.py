"""`decswarm bridge ros2 --dds` against a stock ROS 2: rclpy 9.1.2 on rmw_fastrtps_cpp (Fast
DDS), the Kilted wheels from PyPI, subscribing as any ROS 2 node would (ros2_listen.py).

DDS discovers by multicast, so each test runs the run, the bridge, the Python UAV that
paces it and the ROS node inside a network namespace of its own (loopback only, with a
multicast route on it): nothing leaves it, and tests that run at once do not see each
other. Each also takes a domain of its own, from ROS_DOMAIN_ID, as a ROS user sets it.
The tests need root and iproute2; without them they are skipped, and with CI=true they
fail instead."""

from __future__ import annotations

import csv
import json
import math
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import LAUNCH, binary

HERE = Path(__file__).resolve().parent
DT = 0.5


def prerequisites() -> str | None:
    if os.geteuid() != 0:
        return "not running as root (a network namespace needs CAP_NET_ADMIN)"
    if shutil.which("ip") is None:
        return "`ip` is missing (Debian package iproute2)"
    try:
        import rclpy  # noqa: F401
    except ImportError:
        return "rclpy is missing (pip install './python[test]' installs the ROS 2 Kilted wheels)"
    return None


@pytest.fixture
def netns():
    """A network namespace with loopback up and multicast routed on it; on teardown every
    process in it is killed, by pid, and it is deleted."""
    why = prerequisites()
    if why is not None:
        if os.environ.get("CI") == "true":
            pytest.fail(f"the DDS tests cannot run: {why}; with CI=true they are required")
        pytest.skip(why)
    name = f"dsdds{os.getpid() % 100000}{time.monotonic_ns() % 1000}"
    for cmd in (
        ["ip", "netns", "add", name],
        ["ip", "-n", name, "link", "set", "lo", "up"],
        ["ip", "-n", name, "link", "set", "lo", "multicast", "on"],
        ["ip", "-n", name, "route", "add", "224.0.0.0/4", "dev", "lo"],
    ):
        subprocess.run(cmd, check=True, capture_output=True)
    try:
        yield name
    finally:
        for _ in range(50):
            pids = subprocess.run(["ip", "netns", "pids", name], capture_output=True, text=True).stdout.split()
            if not pids:
                break
            for p in pids:
                try:
                    os.kill(int(p), 9)
                except ProcessLookupError:
                    pass
            time.sleep(0.1)
        subprocess.run(["ip", "netns", "del", name], capture_output=True)


def inside(ns: str, *cmd, env=None, **kw) -> subprocess.Popen:
    return subprocess.Popen(["ip", "netns", "exec", ns, *map(str, cmd)], env=env, text=True, **kw)


def ros_env(domain: int) -> dict[str, str]:
    return {**os.environ, "ROS_DOMAIN_ID": str(domain), "RMW_IMPLEMENTATION": "rmw_fastrtps_cpp"}


def bridged(ns: str, tmp_path: Path, profiles: list[str], *sets: str, ticks: int = 40):
    """A formation-circle run waiting for a Python UAV 8, the bridge over DDS on a domain
    of this test's own, and one listener per QoS profile; once every listener has matched
    every topic, the Python UAV joins and the run flies. Returns the listeners' messages
    (one list per profile) and the run's directory."""
    domain = 1 + os.getpid() % 200
    out = tmp_path / "run"
    run = inside(
        ns, binary(), "run", LAUNCH / "formation-circle.toml", "--out", out, "--run-id", "dds",
        "--remote", "uav:8", "--set", f"max_ticks={ticks}", "--set", "formation.stop_on_arrival=false",
        *[a for s in sets for a in ("--set", s)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )
    first = run.stdout.readline().split()
    assert first[:1] == ["run"], (first, run.stderr.read() if run.poll() is not None else "")
    endpoint = first[3]
    bridge = inside(
        ns, binary(), "bridge", "ros2", "--dds", "--run", "dds", "--connect", endpoint,
        "--zenoh-config", out / "access" / "bridge.json5",
        env=ros_env(domain), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )
    # Each listener writes to a file: a pipe nobody reads until the end would fill and
    # stall it.
    files = [tmp_path / f"{p}.jsonl" for p in profiles]
    listeners = [
        inside(ns, sys.executable, HERE / "ros2_listen.py", "9", p, "4", env=ros_env(domain),
               stdout=f.open("w"), stderr=subprocess.PIPE)
        for p, f in zip(profiles, files)
    ]
    for p, l, f in zip(profiles, listeners, files):
        deadline = time.time() + 60
        while "ready" not in f.read_text() and l.poll() is None and time.time() < deadline:
            time.sleep(0.05)
        assert "ready" in f.read_text(), (p, f.read_text(), l.stderr.read() if l.poll() is not None else "")
    agent_env = {**os.environ, "PYTHONPATH": str(HERE)}
    agent = inside(
        ns, sys.executable, "-m", "decswarm.agent", "--controller", "controllers:Pursuit", "--run", "dds",
        "--connect", endpoint, "--zenoh-config", out / "access" / "uav-8.json5", "--id", "uav-8",
        env=agent_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )
    _, err = run.communicate(timeout=300)
    assert run.returncode == 0, err
    agent.communicate(timeout=60)
    _, berr = bridge.communicate(timeout=60)
    assert bridge.returncode == 0 and "ended" in berr, berr
    got = []
    for l, f in zip(listeners, files):
        _, lerr = l.communicate(timeout=60)
        assert l.returncode == 0, lerr
        got.append([m for m in map(json.loads, f.read_text().splitlines()) if "topic" in m])
    return got, out


def truth(out: Path) -> dict[tuple[str, int], dict[str, str]]:
    with open(out / "ticks.csv", newline="") as f:
        return {(r["agent"], int(r["tick"])): r for r in csv.DictReader(f)}


def check(messages: list[dict], rows, ticks: int, what: str) -> None:
    """Every UAV's odometry and the goals, for every tick, each equal to ticks.csv."""
    seen: dict[str, set[int]] = {}
    for m in messages:
        t = m["sec"] + m["nanosec"] * 1e-9
        tick = round(t / DT)
        assert abs(tick * DT - t) < 1e-9, f"{what}: stamps are tick × dt: {t}"
        assert m["frame"] == "map", m
        seen.setdefault(m["topic"], set()).add(tick)
        if m["topic"] == "/decswarm/goals":
            want = sorted((float(r["goal_x"]), float(r["goal_y"])) for (a, k), r in rows.items() if k == tick and a.startswith("uav"))
            got = sorted(tuple(g) for g in m["goals"])
            assert len(got) == 9 and all(math.isclose(a, b, abs_tol=1e-3) for g, w in zip(got, want) for a, b in zip(g, w)), (what, tick)
            continue
        who = m["topic"].split("/")[2].replace("_", "-")
        row = rows[(who, tick)]
        assert m["child"] == f"{m['topic'].split('/')[2]}/base_link"
        assert math.isclose(m["x"], float(row["x"]), abs_tol=1e-6) and math.isclose(m["y"], float(row["y"]), abs_tol=1e-6), (what, who, tick)
        yaw = 2 * math.atan2(m["qz"], m["qw"])
        assert math.isclose(math.remainder(yaw - float(row["heading"]), 2 * math.pi), 0.0, abs_tol=1e-6)
        assert math.isclose(m["v"], float(row["v"]), abs_tol=1e-6)
    topics = {f"/decswarm/uav_{i}/odom" for i in range(9)} | {"/decswarm/goals"}
    assert set(seen) == topics, (what, sorted(seen))
    for topic, got in seen.items():
        assert got == set(range(ticks)), f"{what}: {topic} lacks ticks {sorted(set(range(ticks)) - got)}"


def test_an_rclpy_node_gets_every_uavs_odometry_for_every_tick_of_a_lockstep_run(netns, tmp_path):
    # Lockstep flies as fast as its UAVs decide; a reliable subscriber whose history holds
    # the run misses nothing (rclpy's default history of 10 can overflow while its Python
    # callbacks fall behind: docs/performance.md measures how often).
    (deep,), out = bridged(netns, tmp_path, ["deep"], ticks=60)
    check(deep, truth(out), 60, "reliable, keep last 1000")


def test_rclpys_default_qos_and_sensor_data_qos_both_get_every_tick_in_real_time(netns, tmp_path):
    (default, sensor), out = bridged(netns, tmp_path, ["default", "sensor"], "clock=realtime", "speed=8", ticks=30)
    rows = truth(out)
    check(default, rows, 30, "rclpy's default QoS")
    check(sensor, rows, 30, "qos_profile_sensor_data")


def retargeted(ns: str, tmp_path: Path, *mode: str, sets: tuple[str, ...] = ()):
    """A formation-circle run that takes goal inputs (`--goals-input`) and waits for a
    Python UAV 8; the bridge over DDS with `--goals`; a ROS node (ros2_goals.py) that, once
    it hears the run's goals, publishes its own. Returns the summary, the events, the rows
    and the node's lines."""
    domain = 1 + (os.getpid() + 101) % 200
    out = tmp_path / "run"
    run = inside(
        ns, binary(), "run", LAUNCH / "formation-circle.toml", "--out", out, "--run-id", "goals",
        "--remote", "uav:8", "--goals-input", *[a for x in sets for a in ("--set", x)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )
    first = run.stdout.readline().split()
    assert first[:1] == ["run"], (first, run.stderr.read() if run.poll() is not None else "")
    endpoint = first[3]
    bridge = inside(
        ns, binary(), "bridge", "ros2", "--dds", "--goals", "--run", "goals", "--connect", endpoint,
        "--zenoh-config", out / "access" / "bridge.json5",
        env=ros_env(domain), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )
    lines_file = tmp_path / "goals.jsonl"
    node = inside(ns, sys.executable, HERE / "ros2_goals.py", *mode, env=ros_env(domain),
                  stdout=lines_file.open("w"), stderr=subprocess.PIPE)
    deadline = time.time() + 60
    while "ready" not in lines_file.read_text() and node.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    assert "ready" in lines_file.read_text(), (lines_file.read_text(), node.stderr.read() if node.poll() is not None else "")
    agent = inside(
        ns, sys.executable, "-m", "decswarm.agent", "--controller", "controllers:Pursuit", "--run", "goals",
        "--connect", endpoint, "--zenoh-config", out / "access" / "uav-8.json5", "--id", "uav-8",
        env={**os.environ, "PYTHONPATH": str(HERE)}, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )
    _, err = run.communicate(timeout=300)
    assert run.returncode == 0, err
    agent.communicate(timeout=60)
    _, berr = bridge.communicate(timeout=60)
    assert bridge.returncode == 0, berr
    _, nerr = node.communicate(timeout=60)
    assert node.returncode == 0, nerr
    summary = json.loads((out / "summary.json").read_text())
    events = [json.loads(x) for x in (out / "events.jsonl").read_text().splitlines()]
    with open(out / "ticks.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    return summary, events, rows, [json.loads(x) for x in lines_file.read_text().splitlines()], berr


def goals_by_tick(rows) -> dict[int, list[tuple[float, float]]]:
    by: dict[int, list] = {}
    for r in rows:
        if r["agent"].startswith("uav-"):
            by.setdefault(int(r["tick"]), []).append((float(r["goal_x"]), float(r["goal_y"])))
    return by


def test_an_rclpy_node_retargets_the_formation_and_every_uav_arrives_at_the_new_goals(netns, tmp_path):
    summary, events, rows, lines, berr = retargeted(netns, tmp_path, "shift", "60", "-40")
    sent = next(m["sent"] for m in lines if "sent" in m)
    assert summary["goals_applied"] == 1 and summary["goals_refused"] == 0, summary
    assert summary["end_reason"] == "arrived", summary
    applied = [e for e in events if e["event"] == "goals"]
    assert len(applied) == 1 and applied[0]["applied"], applied
    assert all(math.isclose(a, b, abs_tol=1e-9) for g, s in zip(applied[0]["goals"], sent) for a, b in zip(g, s))
    by = goals_by_tick(rows)
    first, last = min(by), max(by)
    new = sorted((x, y) for x, y, _ in sent)
    changed = [k for k in sorted(by) if all(math.isclose(a, b, abs_tol=1e-3) for g, w in zip(sorted(by[k]), new) for a, b in zip(g, w))]
    assert changed and changed[0] > first and changed == list(range(changed[0], last + 1)), "the goals change once, mid-run, for good"
    # The world found every UAV within the arrival tolerance (2 m) of its new goal after
    # the last tick's step; a row is the state at the tick's start, a step (v·dt) before.
    assert summary["t_f_s"] == (last + 1) * DT, summary
    for r in rows:
        if int(r["tick"]) == last and r["agent"].startswith("uav-"):
            gap = math.hypot(float(r["x"]) - float(r["goal_x"]), float(r["y"]) - float(r["goal_y"]))
            assert gap <= 2.0 + float(r["v"]) * DT + 1e-6, r
    assert "goal inputs: 1 applied, 0 refused" in berr, berr


def test_bad_goals_from_ros_are_refused_counted_and_the_run_goes_on(netns, tmp_path):
    # The run flies its 200 ticks whatever comes, so that every bad array reaches it.
    sets = ("formation.stop_on_arrival=false", "max_ticks=200")
    summary, events, rows, lines, berr = retargeted(netns, tmp_path, "bad", sets=sets)
    assert [m["sent_bad"] for m in lines if "sent_bad" in m] == ["count", "nan", "inf", "bound", "z"]
    assert summary["goals_applied"] == 0 and summary["goals_refused"] == 5, summary
    refused = [e for e in events if e["event"] == "goals"]
    assert [e["applied"] for e in refused] == [False] * 5, refused
    whys = [e["error"] for e in refused]
    for want, why in zip(["8 goals for 9 UAVs", "not a finite number", "not a finite number", "coordinate bound", "z = 30"], whys):
        assert want in why, whys
    assert (summary["end_reason"], summary["ticks"]) == ("max_ticks", 200), summary
    by = goals_by_tick(rows)
    assert all(sorted(by[k]) == sorted(by[min(by)]) for k in by), "the goals never moved"
    assert "goal inputs: 0 applied, 5 refused" in berr, berr
