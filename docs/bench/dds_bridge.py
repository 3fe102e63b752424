"""`decswarm bridge ros2 --dds` against a stock ROS 2 subscriber (rclpy 9.1.2 on Fast DDS,
python/tests/ros2_listen.py), inside a network namespace this script makes (it needs root;
DDS's multicast stays on its loopback). Needs the test venv (`pip install './python[test]'
scipy`). Usage, BIN defaulting to target/debug/decswarm:

- `dds_bridge.py cost [BIN]`: formation-circle.toml in lockstep for 2000 ticks (arrival out
  of reach), UAV 8 flown by the Python agent in every run (so that the run waits for it,
  and the bridge and its subscriber match before tick 0); five runs with the bridge and a
  subscriber (rclpy's default QoS) attached, each after a plain run: medians in ticks/s
  and the geometric mean of the paired ratios with its t 95 % CI.
- `dds_bridge.py latency N [BIN]`: a realtime run of N UAVs at 10 ticks/s (dt 0.5 s, speed
  5) for 200 ticks, N/10 UAVs a process past 9 UAVs. The latency of each sample is the wall
  time its rclpy callback ran less the wall time a zenoh client of the run (on the bridge's
  credentials) received the world's report of its tick; p50 and p99 over every sample; the
  samples lost are those of the ticks the bridge published that the subscriber never got.
- `dds_bridge.py fastdds N`: the loss side of `latency N` with Fast DDS publishing: an
  rclpy node publishes the same N + 1 topics' messages at 10 ticks/s for 200 ticks, with
  the same subscriber; the samples lost, and the latency from the publishing round's start
  to the callback.
- `dds_bridge.py discovery [BIN]`: the time from a subscriber's start until it has matched
  the 10 topics of a 9-UAV run, five times against the bridge (RustDDS) and five against
  an rclpy publisher of the same topics (Fast DDS), medians."""
import json, math, os, statistics, subprocess, sys, tempfile, time

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
LISTEN = os.path.join(ROOT, "python/tests/ros2_listen.py")
MODE = sys.argv[1]
ARGS = sys.argv[2:]
N = int(ARGS.pop(0)) if MODE in ("latency", "fastdds") else 9
BIN = ARGS[0] if ARGS else os.path.join(ROOT, "target/debug/decswarm")
SC = os.path.join(ROOT, "launch/formation-circle.toml")
ENV = {**os.environ, "ROS_DOMAIN_ID": "7", "RMW_IMPLEMENTATION": "rmw_fastrtps_cpp"}

if "DSBENCH_NS" not in os.environ:
    ns = f"dsbench{os.getpid()}"
    for c in (["ip", "netns", "add", ns], ["ip", "-n", ns, "link", "set", "lo", "up"],
              ["ip", "-n", ns, "link", "set", "lo", "multicast", "on"],
              ["ip", "-n", ns, "route", "add", "224.0.0.0/4", "dev", "lo"]):
        subprocess.run(c, check=True)
    try:
        rc = subprocess.call(["ip", "netns", "exec", ns, "env", f"DSBENCH_NS={ns}", sys.executable, *sys.argv])
    finally:
        for p in subprocess.run(["ip", "netns", "pids", ns], capture_output=True, text=True).stdout.split():
            os.kill(int(p), 9)
        subprocess.run(["ip", "netns", "del", ns])
    sys.exit(rc)

OUT = tempfile.mkdtemp(prefix=f"dds-{MODE}-")


def start_run(out, sets, remote=None):
    args = [BIN, "run", SC, "--out", out] + [a for s in sets for a in ("--set", s)]
    if remote:
        args += ["--remote", remote]
    run = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    first = run.stdout.readline().split()
    return run, first[1], first[3]


def bridge(run_id, ep, out):
    return subprocess.Popen([BIN, "bridge", "ros2", "--dds", "--run", run_id, "--connect", ep, "--zenoh-config",
                             f"{out}/access/bridge.json5"], env=ENV, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)


def listener(n, profile, path, quiet=4):
    return subprocess.Popen([sys.executable, LISTEN, str(n), profile, str(quiet)], env=ENV, stdout=open(path, "w"),
                            stderr=subprocess.DEVNULL)


def wait_ready(path, timeout=120):
    t0 = time.time()
    while time.time() - t0 < timeout:
        for line in open(path):
            if "ready" in line:
                return json.loads(line)["ready"]
        time.sleep(0.02)
    raise SystemExit(f"no subscriber ready within {timeout} s")


def end(*procs):
    for p in procs:
        try:
            p.wait(timeout=60)
        except subprocess.TimeoutExpired:
            p.terminate()
            p.wait()


def fly_uav8(run_id, ep, out):
    """UAV 8, flown by the Python agent (pursuit): the run waits for it, so the bridge and the
    subscriber can match before tick 0; a plain run has it too."""
    env = {**os.environ, "PYTHONPATH": os.path.join(ROOT, "python/tests")}
    return subprocess.Popen([sys.executable, "-m", "decswarm.agent", "--controller", "controllers:Pursuit", "--run",
                             run_id, "--connect", ep, "--zenoh-config", f"{out}/access/uav-8.json5", "--id", "uav-8"],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def cost():
    from scipy import stats
    sets = ["max_ticks=2000", "formation.arrive_tolerance=0.001"]
    res = {False: [], True: []}
    for i in range(5):
        for attach in (False, True):
            out = f"{OUT}/{'with' if attach else 'plain'}-{i}"
            run, run_id, ep = start_run(out, sets, remote="uav:8")
            procs = []
            if attach:
                procs.append(bridge(run_id, ep, out))
                lpath = f"{out}.jsonl"
                procs.append(listener(9, "default", lpath))
                wait_ready(lpath)
            a = fly_uav8(run_id, ep, out)
            run.communicate()
            end(a, *procs)
            s = json.load(open(out + "/summary.json"))
            res[attach].append(s["ticks_per_s"])
            print("with" if attach else "plain", i, round(s["ticks_per_s"], 1), s["ticks"], flush=True)
    med = {k: statistics.median(v) for k, v in res.items()}
    logs = [math.log(w / p) for p, w in zip(res[False], res[True])]
    m, sd = sum(logs) / len(logs), stats.tstd(logs)
    h = stats.t.ppf(0.975, len(logs) - 1) * sd / math.sqrt(len(logs))
    print(f"plain median {med[False]:.1f} ticks/s, with the DDS bridge {med[True]:.1f};"
          f" paired ratio {math.exp(m):.3f} [{math.exp(m - h):.3f}, {math.exp(m + h):.3f}]")


def varint(b, i):
    """bincode's varint at b[i]: (value, next index)."""
    x = b[i]
    if x < 251:
        return x, i + 1
    w = {251: 2, 252: 4, 253: 8}[x]
    return int.from_bytes(b[i + 1:i + 1 + w], "little"), i + 1 + w


def latency():
    import zenoh
    ticks = 200
    sets = ["clock=realtime", "speed=5", f"max_ticks={ticks}", "formation.stop_on_arrival=false", f"uav.count={N}"]
    if N > 9:
        sets += [f"net.uavs_per_process={max(1, N // 10)}"]
    out = f"{OUT}/run"
    # The run waits for its last UAV, flown by the agent below, so that the bridge, the
    # subscriber and the clock's client are all there before tick 0.
    last = N - 1
    run, run_id, ep = start_run(out, sets, remote=f"uav:{last}")
    conf = zenoh.Config.from_file(f"{out}/access/bridge.json5")
    conf.insert_json5("connect/endpoints", json.dumps([ep]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(conf)
    at = {}

    def report(s):
        b = s.payload.to_bytes()
        variant, i = varint(b, 1)
        if variant == 0:  # WorldReport::Tick
            at.setdefault(varint(b, i)[0], time.time())

    sub = session.declare_subscriber(f"swarm/{run_id}/metrics/world/0", report)
    b = bridge(run_id, ep, out)
    lpath = f"{OUT}/listen.jsonl"
    l = listener(N, "default", lpath)
    ready = wait_ready(lpath)
    env = {**os.environ, "PYTHONPATH": os.path.join(ROOT, "python/tests")}
    a = subprocess.Popen([sys.executable, "-m", "decswarm.agent", "--controller", "controllers:Pursuit", "--run", run_id,
                          "--connect", ep, "--zenoh-config", f"{out}/access/uav-{last}.json5", "--id", f"uav-{last}"],
                         env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    run.communicate()
    end(a, b, l)
    sub.undeclare()
    session.close()
    got = [json.loads(x) for x in open(lpath) if '"topic"' in x]
    lat = sorted(m["wall"] - at[round((m["sec"] + m["nanosec"] * 1e-9) / 0.5)] for m in got
                 if round((m["sec"] + m["nanosec"] * 1e-9) / 0.5) in at)
    want = len(at) * (N + 1)
    q = lambda p: lat[min(len(lat) - 1, int(p * len(lat)))] * 1e3
    s = json.load(open(out + "/summary.json"))
    print(f"{N} UAVs, {len(at)} ticks at {s['ticks_per_s']:.2f} ticks/s ({s['deadline_misses']} deadline misses):"
          f" subscriber ready in {ready:.2f} s; {len(got)} of {want} samples"
          f" ({want - len(got)} lost, {100 * (want - len(got)) / want:.2f} %);"
          f" latency p50 {q(0.5):.2f} ms, p99 {q(0.99):.2f} ms")


FAST_DDS_PUBLISHER = """
import rclpy, sys, time
from nav_msgs.msg import Odometry
from geometry_msgs.msg import PoseArray
rclpy.init()
node = rclpy.create_node("fastdds_publisher")
pubs = [node.create_publisher(Odometry, f"/decswarm/uav_{i}/odom", 10) for i in range(9)]
pubs.append(node.create_publisher(PoseArray, "/decswarm/goals", 10))
print("up", flush=True)
while True:
    rclpy.spin_once(node, timeout_sec=0.1)
"""


def discovery():
    out_b, out_f = [], []
    for i in range(5):
        # Against the bridge: a run that waits for a UAV that never comes, so it never ticks.
        out = f"{OUT}/run-{i}"
        run, run_id, ep = start_run(out, ["max_ticks=10"], remote="uav:8")
        b = bridge(run_id, ep, out)
        time.sleep(2.0)  # the bridge has joined the run and made its publishers
        lpath = f"{OUT}/b-{i}.jsonl"
        l = listener(9, "default", lpath, quiet=0.5)
        out_b.append(wait_ready(lpath))
        for p in (l, b, run):
            p.terminate()
        end(l, b, run)
        # Against Fast DDS: an rclpy node publishing the same topics.
        f = subprocess.Popen([sys.executable, "-c", FAST_DDS_PUBLISHER], env=ENV, stdout=subprocess.PIPE, text=True)
        f.stdout.readline()
        time.sleep(2.0)
        lpath = f"{OUT}/f-{i}.jsonl"
        l = listener(9, "default", lpath, quiet=0.5)
        out_f.append(wait_ready(lpath))
        for p in (l, f):
            p.terminate()
        end(l, f)
        print(f"{i}: matched the bridge in {out_b[-1]:.3f} s, Fast DDS in {out_f[-1]:.3f} s", flush=True)
    print(f"median: the bridge (RustDDS) {statistics.median(out_b):.3f} s,"
          f" rclpy (Fast DDS) {statistics.median(out_f):.3f} s")


FAST_DDS_TICKS = """
import json, rclpy, sys, time
from nav_msgs.msg import Odometry
from geometry_msgs.msg import PoseArray, Pose
n = int(sys.argv[1])
rclpy.init()
node = rclpy.create_node("fastdds_ticks")
pubs = [node.create_publisher(Odometry, f"/decswarm/uav_{i}/odom", 10) for i in range(n)]
goals = node.create_publisher(PoseArray, "/decswarm/goals", 10)
while not all(p.get_subscription_count() > 0 for p in pubs):
    rclpy.spin_once(node, timeout_sec=0.01)
t0 = time.time()
for k in range(200):
    at = t0 + k * 0.1
    time.sleep(max(0.0, at - time.time()))
    print(json.dumps({"tick": k, "at": time.time()}), flush=True)
    for i, p in enumerate(pubs):
        m = Odometry()
        m.header.frame_id = "map"
        m.header.stamp.sec, m.header.stamp.nanosec = k // 2, (k % 2) * 500_000_000
        m.pose.pose.position.x = float(i)
        p.publish(m)
    g = PoseArray()
    g.header.frame_id = "map"
    g.header.stamp.sec, g.header.stamp.nanosec = k // 2, (k % 2) * 500_000_000
    g.poses = [Pose() for _ in range(n)]
    goals.publish(g)
time.sleep(1.0)
"""


def fastdds():
    lpath = f"{OUT}/listen.jsonl"
    l = listener(N, "default", lpath)
    p = subprocess.Popen([sys.executable, "-c", FAST_DDS_TICKS, str(N)], env=ENV, stdout=subprocess.PIPE, text=True)
    rounds = [json.loads(x) for x in p.communicate()[0].splitlines()]
    end(l)
    at = {r["tick"]: r["at"] for r in rounds}
    got = [json.loads(x) for x in open(lpath) if '"topic"' in x]
    lat = sorted(m["wall"] - at[round((m["sec"] + m["nanosec"] * 1e-9) / 0.5)] for m in got)
    want = len(at) * (N + 1)
    q = lambda x: lat[min(len(lat) - 1, int(x * len(lat)))] * 1e3
    print(f"Fast DDS, {N} UAVs' topics, {len(at)} rounds at 10/s: {len(got)} of {want} samples"
          f" ({want - len(got)} lost, {100 * (want - len(got)) / want:.2f} %);"
          f" latency from the round's start p50 {q(0.5):.2f} ms, p99 {q(0.99):.2f} ms")


{"cost": cost, "latency": latency, "discovery": discovery, "fastdds": fastdds}[MODE]()
