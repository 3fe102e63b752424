"""A UAV whose controller is Python, flying in a decswarm run as a remote agent does.

Subclass `Uav`, implement `decide`, and `fly` it into a run started with `--remote`:

    class Pursuit(decswarm.Uav):
        def decide(self, tick, me, neighbours, goal):
            return 5.0, 0.0

    decswarm.fly(Pursuit, run="abc", connect="tcp/127.0.0.1:7447",
                 zenoh_config="RUN_DIR/access/uav-3.json5", id="uav-3")

or from a shell: `python -m decswarm.agent --controller module:Class --run … --connect …
--zenoh-config … --id uav-3`.

Each tick it does what a Rust UAV does (docs/tick.md, step 5u): on its navigation
message it subscribes to the UAVs of its watch list (the scoped exchange), publishes its
state at once, waits for the states of tick k of its near list (or of every live UAV with
`[net] state_scope = "all"`) up to the neighbour wait, keeps those within `[net] range_m`
of it, calls `decide`, clamps the control
to the kinematics' bounds as the world does, and puts it. It exits when the run stops or
the world's token goes. An exception in `decide` ends it, so the run records a death.
It applies the run's link faults to what it hears as the Rust agents do (decswarm.links).
It flies formation missions, decentralized, without the safety layer; it refuses any other.
"""

from __future__ import annotations

import argparse
import importlib
import math
import queue
import sys
import threading
import time
import tomllib
from dataclasses import dataclass
from typing import Any

import zenoh

from . import wire
from .links import LinkFilter

__all__ = ["Uav", "UavState", "AgentError", "fly", "main"]

# A UAV no longer in its watch list keeps its subscription this many ticks (the Rust
# agents' UNWATCH_TICKS), so a UAV at the list's edge is not declared and dropped each tick.
UNWATCH_TICKS = 4


class AgentError(RuntimeError):
    """The agent could not join or fly: the message says why."""


@dataclass(frozen=True)
class UavState:
    """A UAV's state as the wire carries it: position (m), speed (m/s), heading (rad), and
    the altitude (m), 0 in the 2D runs a Python UAV flies."""

    id: int
    x: float
    y: float
    v: float
    heading: float
    z: float = 0.0


class Uav:
    """A UAV's controller. `decide` returns the control (f: m/s², phi: bank angle, rad)."""

    def __init__(self, id: int, scenario: dict[str, Any], goal: tuple[float, float]):
        self.id = id
        self.scenario = scenario
        self.goal = goal

    def decide(
        self, tick: int, me: UavState, neighbours: list[UavState], goal: tuple[float, float]
    ) -> tuple[float, float]:
        raise NotImplementedError("a Uav subclass implements decide(tick, me, neighbours, goal)")


def _agent_index(id: str | int) -> int:
    if isinstance(id, int):
        return id
    if not id.startswith("uav-") or not id[4:].isdigit():
        raise AgentError(f"--id {id!r}: expected uav-<i>")
    return int(id[4:])


def _config(connect: str | None, zenoh_config: str | None):
    try:
        conf = zenoh.Config.from_file(zenoh_config) if zenoh_config else zenoh.Config()
    except Exception as e:  # zenoh raises its own ZError
        raise AgentError(f"{zenoh_config}: not a zenoh configuration: {e}") from e
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    conf.insert_json5("listen/endpoints", "[]")
    if connect:
        conf.insert_json5("connect/endpoints", f'["{connect}"]')
    return conf


def put(session, key: str, payload: bytes) -> None:
    """A put as a Rust agent puts: droppable, so that a busy router never waits on it (the
    run's router makes every put droppable anyway)."""
    session.put(key, payload, congestion_control=zenoh.CongestionControl.DROP)


def refusal(payload: bytes, key_id: int, cur: int, n: int = 1000) -> tuple[str | None, Any]:
    """What a UAV at tick `cur` does with a state that came on UAV `key_id`'s key, as a
    Rust UAV does (`uav_node.rs`): refused as "version" or "malformed" when it does not
    decode, as "malformed" when its sender is not its key's, is not one of the run's `n`
    UAVs or holds a number that is not finite, and as "stale" when its tick is more than
    two ticks from `cur`. Returns (None, the state) for one to take."""
    try:
        m = wire.decode("UavStateMsg", payload)
    except wire.DecodeError as e:
        return ("version" if str(e).startswith("wire version") else "malformed"), None
    if m["id"] != key_id or m["id"] >= n or not wire.finite(m):
        return "malformed", None
    if not wire.tick_near(m["tick"], cur, 2, 2):
        return "stale", None
    return None, m


class _Flight:
    """The agent's state, shared between zenoh's callbacks and the main loop."""

    def __init__(self, session, run: str, me: int, reply: dict[str, Any]):
        self.session, self.run, self.me = session, run, me
        self.sc = tomllib.loads(reply["scenario_toml"])
        if self.sc.get("mission") != "formation" or self.sc.get("control") != "decentralized":
            raise AgentError(
                f"run {run} flies a {self.sc.get('control')} {self.sc.get('mission')} mission; "
                "a Python UAV flies decentralized formation missions only"
            )
        if self.sc.get("safety", {}).get("min_separation", 0.0) > 0.0:
            raise AgentError(
                f"run {run} has the safety layer on ([safety] min_separation > 0), which a Python "
                "UAV does not implement: its controls would go unfiltered"
            )
        if self.sc.get("formation", {}).get("shape") in ("sphere", "grid"):
            raise AgentError(
                f"run {run} flies a 3D formation (formation.shape = "
                f"{self.sc['formation']['shape']!r}); a Python UAV flies 2D formations only"
            )
        n = self.sc["uav"]["count"]
        if me >= n:
            raise AgentError(f"uav-{me} is out of range: run {run} has {n} UAVs")
        if len(reply["goals"]) != n:
            raise AgentError(f"run {run}'s configuration has {len(reply['goals'])} goals for {n} UAVs")
        self.n = n
        # the goal in the plane: a 2D formation's altitude is 0
        self.goal = tuple(reply["goals"][me][:2])
        kin = self.sc["uav"]["kinematics"]
        self.f_max, self.phi_max = kin["f_max"], kin["phi_max"]
        if self.sc["clock"] == "lockstep":
            self.wait = 0.9 * self.sc["step_deadline_ms"] / 1e3
        else:
            self.wait = 0.3 * self.sc["dt"] / self.sc["speed"]
        self.scoped = self.sc["net"]["state_scope"] != "all"
        # `[net] range_m`: a UAV farther than this at the tick is not heard.
        self.range = float(self.sc["net"].get("range_m", math.inf))
        self.lock = threading.Lock()
        self.arrived = threading.Condition(self.lock)
        self.states: dict[int, dict[str, Any]] = {}  # the latest state of each UAV heard
        self.dead: set[int] = set()
        self.navs: queue.Queue = queue.Queue()
        self.stopped = threading.Event()
        self.world_seen = False
        self.watched: dict[int, int] = {}  # UAV → the last tick it was in the watch list
        self.subs: dict[int, Any] = {}
        self.keep: list[Any] = []
        self.errors = {"malformed": 0, "version": 0, "stale": 0, "late": 0}
        self.cur = 0  # the tick of the latest navigation, against which states are judged
        self.sent = dict(self.errors)  # the counts last reported
        self.reported = 0.0  # when (time.monotonic)
        # Link faults, enforced on receive as the Rust agents do; a delayed state waits in
        # `held` (due time, state) until it is due.
        self.links = LinkFilter(f"uav-{me}", int(self.sc["seed"]))
        self.held: list[tuple[float, dict[str, Any]]] = []

    def key(self, rest: str) -> str:
        return f"swarm/{self.run}/{rest}"

    def decoded(self, type_name: str, sample) -> Any:
        """The sample's message, or None when it does not decode (counted, and dropped)."""
        try:
            return wire.decode(type_name, sample.payload.to_bytes())
        except wire.DecodeError as e:
            kind = "version" if str(e).startswith("wire version") else "malformed"
            self.errors[kind] += 1
            return None

    def on_state(self, sample) -> None:
        sender = str(sample.key_expr).split("/")[-2]
        with self.arrived:
            cur = self.cur
        why, m = refusal(sample.payload.to_bytes(), int(sender) if sender.isdigit() else -1, cur, self.n)
        if why is not None:
            self.errors[why] += 1
            return
        with self.arrived:
            sender = f"uav-{m['id']}"
            if not self.links.allow(sender, m["tick"]):
                return
            delay = self.links.delay_s(sender)
            if delay > 0.0:
                self.held.append((time.monotonic() + delay, m))
            else:
                self.take(m)
            self.arrived.notify_all()

    def take(self, m: dict[str, Any]) -> None:
        """Keeps a state that was let through, unless a later one of its UAV came first."""
        old = self.states.get(m["id"])
        if old is None or m["tick"] >= old["tick"]:
            self.states[m["id"]] = m

    def release(self) -> float:
        """Takes every held state that is due; returns when the next one is (inf: none)."""
        now = time.monotonic()
        for due, m in sorted((h for h in self.held if h[0] <= now), key=lambda h: h[0]):
            self.take(m)
        self.held = [h for h in self.held if h[0] > now]
        return min((h[0] for h in self.held), default=math.inf)

    def report(self, session, force: bool = False) -> None:
        """Sends the dropped-message counts on `metrics/uav/<i>/errors` when they changed,
        at most every 100 ms unless `force`, as a Rust agent does."""
        with self.arrived:
            counts = dict(self.errors)
        now = time.monotonic()
        if counts == self.sent or (not force and now - self.reported < 0.1):
            return
        put(session, self.key(f"metrics/uav/{self.me}/errors"), wire.encode("ErrorReport", counts))
        self.sent, self.reported = counts, now

    def on_nav(self, sample) -> None:
        nav = self.decoded("Nav", sample)
        if nav is None:
            return
        if wire.finite(nav):
            self.navs.put(nav)
        else:
            self.errors["malformed"] += 1

    def on_ctl(self, sample) -> None:
        c = self.decoded("Ctl", sample)
        if c == "Stop":
            self.stop()
        elif isinstance(c, dict) and "Link" in c:
            with self.arrived:
                self.links.apply(c["Link"])
                self.arrived.notify_all()
        elif isinstance(c, dict) and "FaultsApplied" in c:
            killed = [int(a[4:]) for a in c["FaultsApplied"]["killed"] if a.startswith("uav-")]
            with self.arrived:
                self.dead.update(killed)
                self.arrived.notify_all()

    def on_alive(self, sample) -> None:
        parts = str(sample.key_expr).split("/")
        role, index = parts[-2], parts[-1]
        gone = sample.kind == zenoh.SampleKind.DELETE
        with self.arrived:
            if role == "uav" and index.isdigit() and gone:
                self.dead.add(int(index))
            if role == "world":
                if not gone:
                    self.world_seen = True
                elif self.world_seen:
                    self.stopped.set()
            self.arrived.notify_all()
        if role == "world" and gone and self.world_seen:
            self.navs.put(None)

    def stop(self) -> None:
        self.stopped.set()
        self.navs.put(None)
        with self.arrived:
            self.arrived.notify_all()

    def rescope(self, tick: int, watch: list[int]) -> set[int]:
        """Subscribes to the watch list's new UAVs and drops those out of it for
        UNWATCH_TICKS. Returns the UAVs subscribed only now."""
        fresh = set()
        for j in (j for j in watch if j < self.n):
            if j not in self.subs and j != self.me:
                self.subs[j] = self.session.declare_subscriber(self.key(f"uav/{j}/state"), self.on_state)
                fresh.add(j)
            self.watched[j] = tick
        for j in [j for j, t in self.watched.items() if tick - t >= UNWATCH_TICKS]:
            del self.watched[j]
            sub = self.subs.pop(j, None)
            if sub is not None:
                sub.undeclare()
            with self.lock:
                self.states.pop(j, None)
        return fresh

    def gather(self, tick: int, wanted: set[int]) -> list[dict[str, Any]]:
        """The states of tick `tick` of the wanted UAVs, waiting for them up to the
        neighbour wait (a dead one is not waited for)."""
        deadline = time.monotonic() + self.wait
        with self.arrived:
            while True:
                next_due = self.release()
                # A state lost on a faulty link is known in advance: it is not waited for.
                missing = [
                    j
                    for j in wanted
                    if j not in self.dead
                    and self.links.allow(f"uav-{j}", tick)
                    and self.states.get(j, {}).get("tick") != tick
                ]
                now = time.monotonic()
                left = deadline - now
                if not missing or left <= 0 or self.stopped.is_set():
                    break
                self.arrived.wait(min(left, max(next_due - now, 0.0)))
            return [self.states[j] for j in sorted(wanted) if self.states.get(j, {}).get("tick") == tick]


def fly(
    controller: type[Uav],
    run: str,
    connect: str | None = None,
    zenoh_config: str | None = None,
    id: str | int = "uav-0",
    join_timeout: float = 60.0,
) -> None:
    """Joins run `run` as UAV `id` and flies it with `controller` until the run stops.
    Raises AgentError when it cannot join (wrong credentials, no such run, another
    mission), and whatever `decide` raises."""
    me = _agent_index(id)
    conf = _config(connect, zenoh_config)
    try:
        session = zenoh.open(conf)
    except Exception as e:
        raise AgentError(
            f"uav-{me} cannot open a zenoh session to {connect}: the router refused it or is not "
            f"there; check that {zenoh_config or '--zenoh-config'} holds this run's credentials "
            f"for uav-{me} ({e})"
        ) from e
    try:
        _fly(session, controller, run, me, join_timeout)
    finally:
        session.close()


def _fly(session, controller: type[Uav], run: str, me: int, join_timeout: float) -> None:
    reply = _join(session, run, me, join_timeout)
    fl = _Flight(session, run, me, reply)
    uav = controller(me, fl.sc, fl.goal)
    state_key = session.declare_keyexpr(fl.key(f"uav/{me}/state"))
    control_key = session.declare_keyexpr(fl.key(f"uav/{me}/control"))
    fl.keep += [
        session.liveliness().declare_subscriber(fl.key("alive/**"), fl.on_alive, history=True),
        session.declare_subscriber(fl.key(f"uav/{me}/nav"), fl.on_nav),
        session.declare_subscriber(fl.key("ctl"), fl.on_ctl),
    ]
    if not fl.scoped:
        fl.keep.append(session.declare_subscriber(fl.key("uav/*/state"), fl.on_state))
    else:
        # Tick 0's near list may hold any UAV, and its states come right after the first
        # navigation: every UAV's key is subscribed before the token, and those outside the
        # watch lists go UNWATCH_TICKS ticks in (a Rust UAV computes its tick-0 watch list
        # from the start states instead).
        for j in range(fl.n):
            if j != me:
                fl.subs[j] = session.declare_subscriber(fl.key(f"uav/{j}/state"), fl.on_state)
                fl.watched[j] = 0
    # The token goes last: once the orchestrator sees it, every subscription is in place.
    fl.keep.append(session.liveliness().declare_token(fl.key(f"alive/uav/{me}")))
    try:
        _loop(session, fl, uav, me, state_key, control_key)
    finally:
        try:
            fl.report(session, force=True)
        except Exception:  # the run's router may be gone at the end; the counts go with it
            pass


def _loop(session, fl: _Flight, uav: Uav, me: int, state_key, control_key) -> None:
    """Each navigation: the state sent, the neighbours' states gathered, the control decided
    and sent, until the run stops."""
    last = -1
    while True:
        nav = fl.navs.get()
        if nav is None or fl.stopped.is_set():
            return
        k = nav["tick"]
        if k <= last and last >= 0:
            continue
        last = k
        with fl.arrived:
            fl.cur = k
        fresh: set[int] = set()
        if fl.scoped and nav["scope"] is not None:
            fresh = fl.rescope(k, nav["scope"]["watch"])
        # The goal is the world's from this tick on (a goal input may have moved it).
        fl.goal = (nav["goal"][0], nav["goal"][1])
        uav.goal = fl.goal
        goal = [*fl.goal, 0.0]
        state = {"tick": k, "id": me, "state": nav["state"], "goal": goal, "estimates": [], "meas": []}
        put(session, state_key, wire.encode("UavStateMsg", state))
        if fl.scoped and nav["scope"] is not None:
            wanted = {j for j in nav["scope"]["near"] if j < fl.n} - fresh
        else:
            wanted = set(range(fl.n)) - {me}
        x, y = nav["state"][0], nav["state"][1]
        heard = [m for m in fl.gather(k, wanted) if math.hypot(m["state"][0] - x, m["state"][1] - y) <= fl.range]
        if fl.stopped.is_set():
            return
        t0, c0 = time.perf_counter(), time.thread_time()
        neighbours = [UavState(m["id"], *m["state"]) for m in heard]
        f, phi = uav.decide(k, UavState(me, *nav["state"]), neighbours, fl.goal)
        solve_us, cpu_us = (time.perf_counter() - t0) * 1e6, (time.thread_time() - c0) * 1e6
        f, phi = float(f), float(phi)
        if not (math.isfinite(f) and math.isfinite(phi)):
            raise ValueError(f"uav-{me} decided a non-finite control at tick {k}: f={f}, phi={phi}")
        control = {
            "tick": k,
            "id": me,
            "f": min(max(f, -fl.f_max), fl.f_max),
            "phi": min(max(phi, -fl.phi_max), fl.phi_max),
            "climb": 0.0,
            "solve_us": solve_us,
            "cpu_us": cpu_us,
            "status": "Converged",
            "neighbours": [m["id"] for m in heard],
            "tracks": [],
            "safety": False,
        }
        put(session, control_key, wire.encode("ControlMsg", control))
        fl.report(session)


def _join(session, run: str, me: int, timeout: float) -> dict[str, Any]:
    """The run's configuration reply, asked for until `timeout`."""
    start = time.monotonic()
    key = f"swarm/{run}/config"
    while time.monotonic() - start < timeout:
        for r in session.get(key, timeout=5.0):
            if r.ok is None:
                continue
            try:
                return wire.decode("ConfigReply", r.ok.payload.to_bytes())
            except wire.DecodeError:
                continue
        time.sleep(0.05)
    raise AgentError(f"uav-{me}: no configuration for run {run} within {timeout:.0f} s")


def _controller(spec: str) -> type[Uav]:
    module, _, name = spec.partition(":")
    if not module or not name:
        raise AgentError(f"--controller {spec!r}: expected module:Class")
    try:
        cls = getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as e:
        raise AgentError(f"--controller {spec!r}: {e}") from e
    if not (isinstance(cls, type) and issubclass(cls, Uav)):
        raise AgentError(f"--controller {spec!r} is not a decswarm.Uav subclass")
    return cls


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m decswarm.agent", description="Fly a Python UAV in a decswarm run.")
    p.add_argument("--controller", required=True, help="module:Class, a decswarm.Uav subclass")
    p.add_argument("--run", required=True, help="the run's id (decswarm run prints it)")
    p.add_argument("--connect", help="the run's endpoint, e.g. tcp/127.0.0.1:7447")
    p.add_argument("--zenoh-config", help="the agent's credentials: RUN_DIR/access/uav-<i>.json5")
    p.add_argument("--id", required=True, help="uav-<i>")
    p.add_argument("--join-timeout", type=float, default=60.0)
    a = p.parse_args(argv)
    try:
        fly(_controller(a.controller), a.run, a.connect, a.zenoh_config, a.id, a.join_timeout)
    except AgentError as e:
        print(f"decswarm agent: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    # As `python -m decswarm.agent` this file runs as `__main__`, apart from the module
    # `decswarm.agent` whose Uav the controllers subclass: the CLI is that module's.
    from decswarm.agent import main as package_main

    sys.exit(package_main())
