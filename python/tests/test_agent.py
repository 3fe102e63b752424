"""Python UAVs in real runs: a real orchestrator, world and Rust UAVs, real zenoh sessions,
and the Python agents as processes of their own, killed with real signals."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import LAUNCH, ROOT, binary
from decswarm.agent import refusal
from decswarm.links import LinkFilter

HERE = Path(__file__).resolve().parent


REFUSED = json.loads((ROOT / "crates" / "proto" / "golden" / "refused.json").read_text())


@pytest.mark.parametrize("case", REFUSED, ids=[c["what"] for c in REFUSED])
def test_a_python_uav_refuses_what_a_rust_uav_refuses(case):
    """The Rust codec test writes these cases (crates/proto/golden/refused.json): each state
    a Rust UAV drops, with why. The Python UAV drops each for the same reason."""
    assert case["type"] == "UavStateMsg"
    why, m = refusal(bytes.fromhex(case["bytes"]), case["key_id"], case["current_tick"])
    assert (why, m) == (case["refused"], None)


def orchestrate(out: Path, run_id: str, remote: str, *extra: str) -> tuple[subprocess.Popen, str]:
    """Starts a closed formation-circle run waiting for `remote`; returns it and its endpoint."""
    p = subprocess.Popen(
        [binary(), "run", LAUNCH / "formation-circle.toml", "--out", out, "--run-id", run_id, "--remote", remote, *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    first = p.stdout.readline().split()
    assert first[:2] == ["run", run_id] and first[2] == "at", first
    return p, first[3]


def agent(run_id: str, endpoint: str, out: Path, i: int, controller: str, log: Path | None = None, creds: Path | None = None):
    env = {**os.environ, "PYTHONPATH": str(HERE)}
    if log is not None:
        env["DECSWARM_TEST_LOG"] = str(log)
    cmd = [sys.executable, "-m", "decswarm.agent", "--controller", controller, "--run", run_id]
    cmd += ["--connect", endpoint, "--zenoh-config", str(creds or out / "access" / f"uav-{i}.json5"), "--id", f"uav-{i}"]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def finish(p: subprocess.Popen, timeout: float = 120) -> tuple[int, str, str]:
    try:
        out, err = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        p.kill()
        out, err = p.communicate()
        pytest.fail(f"{p.args} did not end within {timeout} s:\n{err}")
    return p.returncode, out, err


def rows(out: Path, agent_name: str) -> list[dict[str, str]]:
    with open(out / "ticks.csv", newline="") as f:
        return [r for r in csv.DictReader(f) if r["agent"] == agent_name]


def test_two_python_uavs_and_seven_rust_uavs_arrive_with_the_python_controls_in_ticks_csv(tmp_path):
    out, log = tmp_path / "run", tmp_path / "decisions.csv"
    orch, ep = orchestrate(out, "py-arrive", "uav:7-8")
    agents = [agent("py-arrive", ep, out, i, "controllers:Logged", log) for i in (7, 8)]
    code, _, err = finish(orch)
    assert code == 0, err
    for a in agents:
        c, _, e = finish(a, 30)
        assert c == 0, f"a Python UAV exits cleanly on the run's stop: {e}"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["end_reason"] == "arrived" and summary["deadline_misses"] == 0, summary
    decided = {}
    for line in log.read_text().splitlines():
        i, k, f, phi = line.split(",")
        decided[(int(i), int(k))] = (float(f), float(phi))
    kin = {"f_max": 5.0, "phi_max": 0.7853981633974483}
    for i in (7, 8):
        got = rows(out, f"uav-{i}")
        assert len(got) == summary["ticks"]
        for r in got:
            f, phi = decided[(i, int(r["tick"]))]
            f, phi = max(-kin["f_max"], min(kin["f_max"], f)), max(-kin["phi_max"], min(kin["phi_max"], phi))
            assert abs(float(r["f"]) - f) < 1e-6 and abs(float(r["phi"]) - phi) < 1e-6, (i, r, f, phi)
    # Its neighbours come from the scoped exchange, from tick 0 on.
    assert any(rows(out, f"uav-{i}")[0]["neighbours"] for i in (7, 8))
    assert all(any(r["neighbours"] for r in rows(out, f"uav-{i}")[1:]) for i in (7, 8))


def test_a_python_uav_killed_mid_run_is_a_death_and_the_run_goes_on(tmp_path):
    out = tmp_path / "run"
    orch, ep = orchestrate(out, "py-kill", "uav:8", "--set", "max_ticks=60", "--set", "formation.stop_on_arrival=false")
    a = agent("py-kill", ep, out, 8, "controllers:Logged", tmp_path / "log.csv")
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and len(rows(out, "uav-8") if (out / "ticks.csv").exists() else []) < 10:
        time.sleep(0.05)
    a.send_signal(signal.SIGKILL)
    code, _, err = finish(orch)
    assert code == 0, err
    assert a.wait() == -signal.SIGKILL
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ticks"] == 60 and summary["end_reason"] == "max_ticks"
    assert [d["id"] for d in summary["deaths"]] == ["uav-8"], summary["deaths"]
    assert len(rows(out, "uav-0")) == 60, "the others flew on"


def test_a_controller_that_raises_ends_its_agent_and_the_run_records_a_death(tmp_path):
    out = tmp_path / "run"
    orch, ep = orchestrate(out, "py-raise", "uav:8", "--set", "max_ticks=30", "--set", "formation.stop_on_arrival=false")
    a = agent("py-raise", ep, out, 8, "controllers:Faulty")
    code, _, err = finish(orch)
    assert code == 0, err
    c, _, e = finish(a, 30)
    assert c != 0 and "a controller bug at tick 5" in e, e
    summary = json.loads((out / "summary.json").read_text())
    assert [d["id"] for d in summary["deaths"]] == ["uav-8"], summary["deaths"]


def test_a_python_uav_with_wrong_credentials_is_refused_with_a_clear_error(tmp_path):
    out = tmp_path / "run"
    orch, ep = orchestrate(out, "py-creds", "uav:7", "--join-timeout", "5")
    good = (out / "access" / "uav-7.json5").read_text()
    bad = tmp_path / "bad.json5"
    bad.write_text(good.replace('"user": "uav-7"', '"user": "uav-6"'))
    assert bad.read_text() != good
    c, _, e = finish(agent("py-creds", ep, out, 7, "controllers:Logged", tmp_path / "log.csv", creds=bad), 30)
    assert c == 2, e
    assert "uav-7 cannot open a zenoh session" in e and "credentials" in e, e
    code, _, err = finish(orch)
    assert code == 2 and "did not join" in err, err


def test_a_python_uav_hears_exactly_what_the_runs_link_faults_let_through(tmp_path):
    # Every UAV's state to every UAV, half of them lost: the Python UAV plans with each
    # state its link filter lets through, the same set the Rust filter's table gives.
    out = tmp_path / "run"
    faults = 'faults=[{ at_tick = 0, kind = "loss", p = 0.5 }]'
    extra = ["--set", "max_ticks=40", "--set", "formation.stop_on_arrival=false", "--set", 'net.state_scope="all"']
    orch, ep = orchestrate(out, "py-loss", "uav:8", "--set", faults, *extra)
    a = agent("py-loss", ep, out, 8, "controllers:Logged", tmp_path / "log.csv")
    code, _, err = finish(orch)
    assert code == 0, err
    assert finish(a, 30)[0] == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ticks"] == 40 and summary["deadline_misses"] == 0, summary
    f = LinkFilter("uav-8", summary["seed"])
    f.apply({"Loss": {"link": None, "p": 0.5}})
    for r in rows(out, "uav-8"):
        k = int(r["tick"])
        heard = {int(j) for j in r["neighbours"].split(";") if j}
        assert heard == {j for j in range(8) if f.allow(f"uav-{j}", k)}, (k, heard)


def test_a_python_uav_refuses_a_run_with_the_safety_layer(tmp_path):
    out = tmp_path / "run"
    orch, ep = orchestrate(out, "py-safe", "uav:8", "--join-timeout", "5", "--set", "safety.min_separation=5.0")
    c, _, e = finish(agent("py-safe", ep, out, 8, "controllers:Logged", tmp_path / "log.csv"), 30)
    assert c == 2 and "safety layer" in e and "min_separation" in e, e
    code, _, err = finish(orch)
    assert code == 2 and "did not join" in err, err


def test_a_python_uav_refuses_a_three_d_formation(tmp_path):
    out = tmp_path / "run"
    sphere = ("--set", 'formation.shape="sphere"', "--set", "formation.center=[300.0, 300.0, 60.0]")
    orch, ep = orchestrate(out, "py-3d", "uav:8", "--join-timeout", "5", *sphere)
    c, _, e = finish(agent("py-3d", ep, out, 8, "controllers:Logged", tmp_path / "log.csv"), 30)
    assert c == 2 and "3D formation" in e and "sphere" in e, e
    code, _, err = finish(orch)
    assert code == 2 and "did not join" in err, err


def test_the_example_flies_two_uavs_and_plots_the_run(tmp_path):
    out = tmp_path / "example"
    p = subprocess.run(
        [sys.executable, HERE.parent / "examples" / "fly_two.py", "--decswarm", binary(), "--out", out],
        capture_output=True,
        text=True,
        timeout=180,
        cwd=HERE.parent / "examples",
    )
    assert p.returncode == 0, p.stderr
    assert p.stdout.startswith("T_f ") and (out / "tracks.png").stat().st_size > 10_000, p.stdout
    assert json.loads((out / "summary.json").read_text())["end_reason"] == "arrived"


def test_a_far_future_state_and_a_decode_bomb_do_not_blind_a_python_uav(tmp_path):
    # An insider with uav-4's credentials puts, on uav-4's own key, a valid state of the
    # last tick there is and a state of 20,000 empty estimates, every 5 ms for the whole
    # run. The Python UAV counts the first stale (the router drops the second at its cap)
    # and hears the real uav-4 every tick.
    import threading

    import zenoh

    from decswarm import wire
    from decswarm.agent import _config

    out = tmp_path / "run"
    extra = ["--set", "max_ticks=60", "--set", "formation.stop_on_arrival=false", "--set", 'net.state_scope="all"']
    orch, ep = orchestrate(out, "py-blind", "uav:8", *extra)
    insider = zenoh.open(_config(ep, str(out / "access" / "uav-4.json5")))
    state = {"id": 4, "state": [1.0, 2.0, 3.0, 0.5, 0.0], "goal": [0.0, 0.0, 0.0], "meas": []}
    far = wire.encode("UavStateMsg", {**state, "tick": 2**64 - 1, "estimates": []})
    empty = {"target": 0, "x": [], "p": []}
    bomb = wire.encode("UavStateMsg", {**state, "tick": 1, "estimates": [empty] * 20_000})
    assert len(bomb) > 60_000
    stop = threading.Event()

    def attack() -> None:
        while not stop.is_set():
            insider.put("swarm/py-blind/uav/4/state", far)
            insider.put("swarm/py-blind/uav/4/state", bomb)
            time.sleep(0.005)

    t = threading.Thread(target=attack)
    t.start()
    try:
        a = agent("py-blind", ep, out, 8, "controllers:Logged", tmp_path / "log.csv")
        code, _, err = finish(orch)
        assert code == 0, err
        assert finish(a, 30)[0] == 0
    finally:
        stop.set()
        t.join()
        insider.close()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ticks"] == 60 and summary["deadline_misses"] == 0, summary
    assert summary["decode_errors_by_process"].get("uav-8", 0) > 0, "the far-future states reached it, counted"
    got = rows(out, "uav-8")
    assert len(got) == 60
    for r in got:
        assert "4" in r["neighbours"].split(";"), f"uav-8 heard the real uav-4 at tick {r['tick']}: {r}"
