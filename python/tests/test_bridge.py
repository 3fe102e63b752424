"""`decswarm bridge ros2` against an independent reading of rmw_zenoh's wire: a real run, the
bridge as its read-only user, a zenoh router standing in for the ROS 2 system's
(rmw_zenohd), and this suite subscribed to it as a ROS node's session would be. `rosbags`
(its own CDR codec and RIHS01 type hashes) decodes every sample; the values are checked
against the run's own ticks.csv."""

from __future__ import annotations

import csv
import json
import math
import socket
import subprocess
import time
from collections import defaultdict
from pathlib import Path

import pytest
import zenoh
from rosbags.typesys import Stores, get_typestore

from conftest import LAUNCH, binary

STORE = get_typestore(Stores.ROS2_JAZZY)
DT = 0.5


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def ros_session(port: int) -> zenoh.Session:
    """A client session of the 'ROS' router, retried until the router is up."""
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", f'["tcp/127.0.0.1:{port}"]')
    conf.insert_json5("scouting/multicast/enabled", "false")
    for _ in range(100):
        try:
            return zenoh.open(conf)
        except zenoh.ZError:
            time.sleep(0.1)
    pytest.fail(f"no router on {port}")


def ros_type(dds: str) -> str:
    """`nav_msgs::msg::dds_::Odometry_` → `nav_msgs/msg/Odometry`."""
    pkg, kind, _, name = dds.split("::")
    return f"{pkg}/{kind}/{name.rstrip('_')}"


def bridged(tmp_path: Path, launch: str, *sets: str):
    """Runs `launch` in real time with the bridge attached; returns the samples the ROS side
    received, the tokens it saw while the bridge was up and after it left, the run's
    directory and the bridge's stderr."""
    port = free_port()
    router = subprocess.Popen(
        [binary(), "router", "--listen", f"tcp/127.0.0.1:{port}", "--open"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    children = [router]
    try:
        ros = ros_session(port)
        samples: list[tuple[str, bytes, bytes]] = []
        sub = ros.declare_subscriber(
            "0/decswarm/**",
            lambda s: samples.append((str(s.key_expr), s.payload.to_bytes(), s.attachment.to_bytes() if s.attachment else b"")),
        )
        out = tmp_path / "run"
        args = [binary(), "run", LAUNCH / f"{launch}.toml", "--out", out]
        for s in ("clock=realtime", "speed=8", *sets):
            args += ["--set", s]
        run = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        children.append(run)
        first = run.stdout.readline().split()
        assert first[:1] == ["run"] and first[2:3] == ["at"], (first, run.stderr.read() if run.poll() else "")
        run_id, endpoint = first[1], first[3]
        bridge = subprocess.Popen(
            [binary(), "bridge", "ros2", "--run", run_id, "--connect", endpoint,
             "--zenoh-config", out / "access" / "bridge.json5", "--ros-connect", f"tcp/127.0.0.1:{port}"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )
        children.append(bridge)
        tokens: set[str] = set()
        deadline = time.time() + 60
        while run.poll() is None and time.time() < deadline:
            for r in ros.liveliness().get("@ros2_lv/0/**", timeout=1.0):
                if r.ok is not None:
                    tokens.add(str(r.ok.key_expr))
            time.sleep(0.2)
        run.communicate(timeout=60)
        assert run.returncode == 0, run.stderr
        _, err = bridge.communicate(timeout=30)
        assert bridge.returncode == 0, err
        time.sleep(0.3)
        after = {str(r.ok.key_expr) for r in ros.liveliness().get("@ros2_lv/0/**", timeout=1.0) if r.ok is not None}
        sub.undeclare()
        ros.close()
        return samples, tokens, after, out, err
    finally:
        for c in reversed(children):
            if c.poll() is None:
                c.terminate()
            c.wait(timeout=30)


def truth(out: Path) -> dict[tuple[str, int], dict[str, str]]:
    with open(out / "ticks.csv", newline="") as f:
        return {(r["agent"], int(r["tick"])): r for r in csv.DictReader(f)}


def check_samples(samples, tokens, rows):
    """Every sample decodes with rosbags under the hash its key names, carries rmw_zenoh's
    attachment, and states the truth of its tick; every topic has its publisher's token."""
    by_key: dict[str, list] = defaultdict(list)
    for key, payload, attachment in samples:
        by_key[key].append((payload, attachment))
    topics = {}
    for key, got in by_key.items():
        parts = key.split("/")
        assert parts[0] == "0", key
        dds, rihs = parts[-2], parts[-1]
        name = ros_type(dds)
        assert rihs == STORE.hash_rihs01(name), f"{key}: the type hash is {name}'s"
        topic = "/" + "/".join(parts[1:-2])
        topics[topic] = (dds, rihs)
        seqs, gids = [], set()
        for payload, attachment in got:
            assert payload[:4] == b"\x00\x01\x00\x00", "CDR little-endian"
            assert len(attachment) == 33 and attachment[16] == 16, attachment.hex()
            seqs.append(int.from_bytes(attachment[:8], "little", signed=True))
            stamp_ns = int.from_bytes(attachment[8:16], "little", signed=True)
            assert abs(stamp_ns / 1e9 - time.time()) < 600, "the source time is the wall clock"
            gids.add(attachment[17:])
            msg = STORE.deserialize_cdr(payload, name)
            assert msg.header.frame_id == "map"
            t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
            tick = round(t / DT)
            assert abs(tick * DT - t) < 1e-9, f"stamps are tick × dt: {t}"
            if name == "nav_msgs/msg/Odometry":
                who = parts[2].replace("_", "-")  # uav_3 → uav-3, target_0 → target-0
                row = rows[(who, tick)]
                p, q = msg.pose.pose.position, msg.pose.pose.orientation
                assert math.isclose(p.x, float(row["x"]), abs_tol=1e-6) and math.isclose(p.y, float(row["y"]), abs_tol=1e-6)
                assert p.z == 0.0 and q.x == 0.0 and q.y == 0.0 and math.isclose(q.z**2 + q.w**2, 1.0)
                yaw = 2 * math.atan2(q.z, q.w)
                heading = float(row["heading"])
                assert math.isclose(math.remainder(yaw - heading, 2 * math.pi), 0.0, abs_tol=1e-6)
                assert msg.child_frame_id == f"{parts[2]}/base_link"
                if who.startswith("uav"):
                    assert math.isclose(msg.twist.twist.linear.x, float(row["v"]), abs_tol=1e-6)
            else:
                assert name == "geometry_msgs/msg/PoseArray" and topic == "/decswarm/goals"
                goals = sorted((g.position.x, g.position.y) for g in msg.poses)
                want = sorted((float(r["goal_x"]), float(r["goal_y"])) for (a, k), r in rows.items() if k == tick and a.startswith("uav"))
                # ticks.csv writes goals to the millimetre, states to the micrometre.
                assert len(goals) == len(want) and all(math.isclose(a, b, abs_tol=1e-3) for g, w in zip(goals, want) for a, b in zip(g, w))
        assert seqs[0] == 1 and all(b > a for a, b in zip(seqs, seqs[1:])), f"{key}: sequence numbers from 1 up"
        assert len(gids) == 1, f"{key}: one publisher"
    # The ROS graph: the node, and one publisher token per topic with its type and hash.
    node = [t for t in tokens if t.split("/")[5] == "NN"]
    assert len(node) == 1 and node[0].endswith("/decswarm_bridge"), node
    zid = node[0].split("/")[2]
    for topic, (dds, rihs) in topics.items():
        mangled = topic.replace("/", "%")
        mine = [t for t in tokens if f"/MP/%/%/decswarm_bridge/{mangled}/{dds}/{rihs}/" in t]
        assert len(mine) == 1 and mine[0].split("/")[2] == zid, (topic, sorted(tokens))
    return topics


def test_a_formation_run_reaches_ros_2_as_odometry_and_goals(tmp_path):
    samples, tokens, after, out, err = bridged(tmp_path, "formation-circle", "max_ticks=40", "formation.stop_on_arrival=false")
    topics = check_samples(samples, tokens, truth(out))
    assert set(topics) == {f"/decswarm/uav_{i}/odom" for i in range(9)} | {"/decswarm/goals"}, sorted(topics)
    odom = [k for k, *_ in samples if "/uav_0/" in k]
    assert len(odom) >= 30, f"most of the 40 ticks: {len(odom)}"
    assert "ended" in err, err
    assert not after, f"the tokens go with the bridge: {after}"


def test_a_tracking_run_adds_the_targets_truth(tmp_path):
    samples, tokens, after, out, err = bridged(tmp_path, "tracking-single", "max_ticks=30")
    topics = check_samples(samples, tokens, truth(out))
    assert "/decswarm/target_0/odom" in topics, sorted(topics)


def test_the_bridge_without_credentials_is_refused_with_a_clear_error(tmp_path):
    out = tmp_path / "run"
    run = subprocess.Popen(
        [binary(), "run", LAUNCH / "formation-circle.toml", "--out", out, "--remote", "uav:8", "--join-timeout", "20"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        first = run.stdout.readline().split()
        p = subprocess.run(
            [binary(), "bridge", "ros2", "--run", first[1], "--connect", first[3], "--ros-connect", "tcp/127.0.0.1:9",
             "--join-timeout", "2"],
            capture_output=True, text=True, timeout=60,
        )
        assert p.returncode == 1, p.stderr
        assert "bridge.json5" in p.stderr and "zenoh_" not in p.stderr, p.stderr
    finally:
        run.terminate()
        run.communicate(timeout=60)


def _varint(n: int) -> bytes:
    """bincode's varint, as decswarm's codec writes lengths."""
    if n < 251:
        return bytes([n])
    if n < 2**16:
        return b"\xfb" + n.to_bytes(2, "little")
    return b"\xfc" + n.to_bytes(4, "little")


def goals_request(goals) -> bytes:
    """A `GoalsRequest` by hand: the version byte, the list's length, each goal's doubles."""
    import struct
    from decswarm import wire
    return bytes([wire.WIRE_VERSION]) + _varint(len(goals)) + b"".join(struct.pack("<3d", *g) for g in goals)


def bridge_session(out: Path, endpoint: str) -> zenoh.Session:
    conf = zenoh.Config.from_file(str(out / "access" / "bridge.json5"))
    conf.insert_json5("connect/endpoints", f'["{endpoint}"]')
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf)


def test_the_bridge_user_may_ask_for_goals_and_do_nothing_else(tmp_path):
    """With the bridge's credentials, a client tries everything beyond its grant: a stop on
    `ctl`, a NaN control and a forged state for UAV 3, a kill through `ctl/inject`, a token
    of UAV 3. The run's router drops each: the run flies all its ticks, nobody dies, and no
    process counts a message it should never have received. A goal input, granted with
    `--goals-input`, is answered; without it the run does not answer."""
    from decswarm import wire
    for goals_input in (True, False):
        out = tmp_path / f"run-{goals_input}"
        args = [binary(), "run", LAUNCH / "formation-circle.toml", "--out", out, "--set", "clock=realtime",
                "--set", "speed=8", "--set", "max_ticks=40", "--set", "formation.stop_on_arrival=false"]
        run = subprocess.Popen(args + (["--goals-input"] if goals_input else []), stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
        try:
            first = run.stdout.readline().split()
            run_id, endpoint = first[1], first[3]
            s = bridge_session(out, endpoint)
            root = f"swarm/{run_id}"
            time.sleep(1.0)
            s.put(f"{root}/ctl", wire.encode("Ctl", "Stop"))
            control = {"tick": 3, "id": 3, "f": math.nan, "phi": 0.0, "climb": 0.0, "solve_us": 0.0, "cpu_us": 0.0,
                       "status": "Converged", "neighbours": [], "tracks": [], "safety": False}
            for k in range(40):
                control["tick"] = k
                s.put(f"{root}/uav/3/control", wire.encode("ControlMsg", control))
            state = {"tick": 5, "id": 3, "state": [0.0, 0.0, 5.0, 0.0, 0.0], "goal": [0.0, 0.0, 0.0],
                     "estimates": [], "meas": []}
            s.put(f"{root}/uav/3/state", wire.encode("UavStateMsg", state))
            token = s.liveliness().declare_token(f"{root}/alive/uav/3")
            kill = json.dumps({"kind": "kill", "target": "uav-3"})
            req = bytes([wire.WIRE_VERSION]) + _varint(len(kill)) + kill.encode()
            assert not [r for r in s.get(f"{root}/ctl/inject", payload=req, timeout=2.0) if r.ok is not None], \
                "the bridge cannot inject"
            goals = [[300.0 + 50 * math.cos(2 * math.pi * i / 9), 300.0 + 50 * math.sin(2 * math.pi * i / 9), 0.0]
                     for i in range(9)]
            answers = [r.ok.payload.to_bytes() for r in s.get(f"{root}/ctl/goals", payload=goals_request(goals),
                                                           timeout=3.0) if r.ok is not None]
            if goals_input:
                assert len(answers) == 1 and answers[0][1] == 1, f"the goal input is answered, applied: {answers}"
            else:
                assert not answers, "a run without --goals-input takes no goals"
            _, err = run.communicate(timeout=120)
            token.undeclare()
            s.close()
        finally:
            if run.poll() is None:
                run.terminate()
                run.communicate(timeout=60)
        assert run.returncode == 0, err
        summary = json.loads((out / "summary.json").read_text())
        assert (summary["ticks"], summary["end_reason"], summary["deaths"]) == (40, "max_ticks", []), summary
        assert summary["decode_errors"] == 0, f"nothing forged reached a process: {summary['decode_errors_by_process']}"
        assert summary["goals_applied"] == (1 if goals_input else 0), summary
