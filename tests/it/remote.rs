//! Agents that join from elsewhere: `--remote`, the join timeout, a host router, an external
//! router, and closed runs (per-run credentials and access rules). Real processes and real
//! Zenoh sessions on loopback.

use std::process::{Command, Stdio};
use std::time::Duration;

use crate::common::*;

const T: Duration = Duration::from_secs(120);

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// A remote agent of a closed run: its id, the endpoint it connects to, and its credentials.
fn remote_uav(run_id: &str, id: usize, endpoint: &str, out: &std::path::Path) -> std::process::Child {
    Command::new(bin())
        .args(["agent", "uav", "--id", &id.to_string(), "--run", run_id, "--connect", endpoint])
        .args(["--zenoh-config", &creds(out, &format!("uav-{id}"))])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

#[test]
fn remote_agents_join_with_their_credentials_directly_and_through_a_host_router() {
    let dir = tmpdir("remote");
    let sc = variant("formation-circle.toml", &dir, &[("max_ticks", "40")]);
    let out = dir.join("out");
    let mut orch = start_with(&sc, &out, &["--remote", "uav:7-8", "--run-id", "joinme"]);
    let (run_id, endpoint) = run_id_and_endpoint(&first_line(&mut orch));
    assert_eq!(run_id, "joinme");
    // A router is closed by default too.
    let (code, _, stderr) = decswarm(&["router", "--listen", "tcp/127.0.0.1:1"]);
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains("--access") && stderr.contains("--open"), "{stderr}");
    // uav-7 connects to the run's router; uav-8 to a host router holding the run's rules,
    // which logs in to the run's router as the `router` user.
    let access = out.join("access").display().to_string();
    let (router, host) = router(&["--connect", &endpoint, "--access", &access]);
    let agents = [remote_uav(&run_id, 7, &endpoint, &out), remote_uav(&run_id, 8, &host, &out)];
    let f = wait(orch, &out, T);
    stop(router);
    f.assert_ok();
    let csv = std::fs::read_to_string(out.join("ticks.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 9 * 40, "nine UAVs, two of them remote");
    for mut a in agents {
        assert!(a.wait().unwrap().success(), "a remote agent exits cleanly on the run's stop");
    }
}

#[test]
fn remote_agents_that_never_join_exit_2_listing_them_and_leave_nothing() {
    let dir = tmpdir("nojoin");
    let sc = variant("formation-circle.toml", &dir, &[]);
    let out = dir.join("out");
    let child = start_with(&sc, &out, &["--remote", "uav:3-4", "--join-timeout", "3", "--run-id", "nojoin-run"]);
    let f = wait(child, &out, T);
    assert_eq!(f.code, 2, "{}", f.stderr);
    assert!(f.stderr.contains("uav-3, uav-4") && f.stderr.contains("within 3 s"), "{}", f.stderr);
    assert!(processes_with("nojoin-run").is_empty(), "no process of the run is left");
    let (code, _, stderr) = decswarm(&["run", sc.to_str().unwrap(), "--remote", "uav:12"]);
    assert_eq!(code, 2);
    assert!(stderr.contains("uav-12"), "{stderr}");
}

/// A `decswarm router` with these flags, listening on a free loopback port, up: the child
/// and its endpoint.
fn router(flags: &[&str]) -> (std::process::Child, String) {
    let ep = format!("tcp/127.0.0.1:{}", free_port());
    let mut router = Command::new(bin())
        .args(["router", "--listen", &ep])
        .args(flags)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    assert!(first_line(&mut router).starts_with("router "), "the router is up");
    (router, ep)
}

/// An open router, as an external router or a stand-in for another zenoh client's.
fn plain_router() -> (std::process::Child, String) {
    router(&["--open"])
}

/// Stops a router started here with SIGTERM, and reaps it.
fn stop(mut router: std::process::Child) {
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(router.id() as i32, libc::SIGTERM) };
    let _ = router.wait();
}

#[test]
fn a_run_works_through_an_external_router() {
    let dir = tmpdir("extrouter");
    let (router, ep) = plain_router();
    let sc = variant("formation-circle.toml", &dir, &[("max_ticks", "40")]);
    let out = dir.join("out");
    // An external router enforces its own rules, so the run says so and wants --open.
    let (code, _, stderr) = decswarm(&["run", sc.to_str().unwrap(), "--connect", &ep]);
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains("--open"), "{stderr}");
    let f = wait(start_with(&sc, &out, &["--connect", &ep, "--open"]), &out, T);
    stop(router);
    f.assert_ok();
    assert!(f.stdout.contains(&format!("at {ep}")), "{}", f.stdout);
    assert_eq!(f.summary().ticks, 40);
}

/// `decswarm inject kill uav-1` with the run's inject credentials.
fn inject_kill_uav1(run_id: &str, endpoint: &str, out: &std::path::Path) -> (i32, String, String) {
    let creds = creds(out, "inject");
    decswarm(&["inject", "kill", "uav-1", "--run", run_id, "--connect", endpoint, "--zenoh-config", &creds])
}

#[test]
fn a_closed_run_admits_only_its_users_each_as_itself() {
    let dir = tmpdir("auth");
    let sc = variant("formation-circle.toml", &dir, &[]);
    let out = dir.join("out");
    let mut orch = start_with(&sc, &out, &["--remote", "uav:8", "--join-timeout", "10", "--run-id", "authrun"]);
    let (run_id, endpoint) = run_id_and_endpoint(&first_line(&mut orch));
    let wrong = dir.join("wrong.json5");
    let right = std::fs::read_to_string(creds(&out, "uav-8")).unwrap();
    let pw = right.split("\"password\": \"").nth(1).unwrap().split('"').next().unwrap();
    std::fs::write(&wrong, right.replace(pw, "guess")).unwrap();
    let uav8 = |extra: &[&str]| {
        Command::new(bin())
            .args(["agent", "uav", "--id", "8", "--run", &run_id, "--connect", &endpoint, "--join-timeout", "2"])
            .args(extra)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .output()
            .unwrap()
    };
    // No credentials, or a wrong password: the session itself is refused.
    for extra in [vec![], vec!["--zenoh-config", wrong.to_str().unwrap()]] {
        let o = uav8(&extra);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains("cannot open a zenoh session"), "{extra:?}: {err}");
    }
    // Nor can anyone inject without the credentials, or with wrong ones; and an agent's
    // credentials may not query `ctl/inject`: no answer comes.
    for (extra, says) in [
        (vec![], "inject.json5"),
        (vec!["--zenoh-config", wrong.to_str().unwrap()], "cannot reach"),
        (vec!["--zenoh-config", &creds(&out, "uav-3")], "no run `authrun` answers"),
    ] {
        let mut args = vec!["inject", "kill", "uav-0", "--run", &run_id, "--connect", &endpoint, "--timeout", "1"];
        args.extend(extra.iter().copied());
        let (code, _, stderr) = decswarm(&args);
        assert_eq!(code, 2, "{extra:?}: inject is refused: {stderr}");
        assert!(stderr.contains(says), "{extra:?}: {stderr}");
        // decswarm's sentence, and none of zenoh's own lines (they go to logs, or to -v).
        assert!(!stderr.contains("zenoh_") && !stderr.contains("zenoh::"), "{extra:?}: zenoh's lines: {stderr}");
    }
    // uav-3's credentials open a session but may not act as uav-8: its liveliness token
    // is dropped at the router, so it does not satisfy the join.
    let mut phantom = Command::new(bin())
        .args(["agent", "uav", "--id", "8", "--run", &run_id, "--connect", &endpoint])
        .args(["--zenoh-config", &creds(&out, "uav-3")])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // With its own credentials, inject reaches the run (which waits for uav-8).
    let (code, _, stderr) = inject_kill_uav1(&run_id, &endpoint, &out);
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains("has not started yet") && stderr.contains("uav-8"), "{stderr}");
    let f = wait(orch, &out, T);
    assert!(out.join("logs/orchestrator.log").is_file(), "the orchestrator's own log, where zenoh's lines go");
    let _ = phantom.kill();
    let _ = phantom.wait();
    assert_eq!(f.code, 2, "the run reports uav-8 missing, the impostor notwithstanding: {}", f.stderr);
    assert!(f.stderr.contains("uav-8"), "{}", f.stderr);
    let events = std::fs::read_to_string(out.join("events.jsonl")).unwrap();
    assert!(!events.contains("\"kill\""), "no kill got through: {events}");
    assert!(processes_with("authrun").is_empty());
}

/// Idle TCP connections that never begin zenoh's handshake, from anyone who can reach the
/// run's port, once held all of zenoh's 100 pending-handshake slots, and `inject` with the
/// run's own credentials could not get in. The run's router holds 4096.
#[test]
fn idle_connections_do_not_lock_an_authenticated_inject_out() {
    let dir = tmpdir("idle");
    let sc = variant("formation-circle.toml", &dir, &[]);
    let out = dir.join("out");
    let mut orch = start_with(&sc, &out, &["--remote", "uav:8", "--join-timeout", "15", "--run-id", "idlerun"]);
    let (run_id, endpoint) = run_id_and_endpoint(&first_line(&mut orch));
    let addr = endpoint.trim_start_matches("tcp/").to_string();
    let idle: Vec<std::net::TcpStream> = (0..1000).map(|_| std::net::TcpStream::connect(&addr).unwrap()).collect();
    let (code, _, stderr) = inject_kill_uav1(&run_id, &endpoint, &out);
    // The run answers (it is waiting for uav-8), so the session got in past 1000 idle links.
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains("has not started yet"), "inject reached the run: {stderr}");
    drop(idle);
    let f = wait(orch, &out, T);
    assert_eq!(f.code, 2, "the run reports uav-8 missing: {}", f.stderr);
    assert!(processes_with("idlerun").is_empty());
}

#[test]
fn an_agent_refuses_a_config_reply_that_does_not_fit_its_scenario() {
    use decswarm_mission::scenario::Scenario;
    use decswarm_proto::{encode, ConfigReply, Keys};
    let (router, ep) = plain_router();
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build().unwrap();
    let out = rt.block_on(async {
        // A real zenoh client that answers `config` with two goals for nine UAVs.
        let net = decswarm_net::ConnectArgs { connect: vec![ep.clone()], ..Default::default() };
        let session = decswarm_net::open(decswarm_net::config(&net, "client").unwrap()).await.unwrap();
        let keys = Keys::new("badconfig");
        let text = std::fs::read_to_string(launch("formation-circle.toml")).unwrap();
        let sc = Scenario::from_toml_str(&text).unwrap();
        let reply = ConfigReply {
            scenario_toml: sc.to_toml(),
            goals: vec![[0.0; 3]; 2],
            observes: vec![],
            edges: vec![],
            starts: vec![[0.0, 0.0, 5.0, 0.0, 0.0]; 9],
        };
        let bytes = encode(&reply);
        let queryable = session.declare_queryable(keys.config()).await.unwrap();
        let key = keys.config();
        tokio::spawn(async move {
            while let Ok(q) = queryable.recv_async().await {
                let _ = q.reply(key.clone(), bytes.clone()).await;
            }
        });
        let ep2 = ep.clone();
        let agent = ["agent", "uav", "--id", "0", "--run", "badconfig", "--connect", &ep2, "--join-timeout", "3"]
            .map(String::from);
        let out = tokio::task::spawn_blocking(move || Command::new(bin()).args(agent).stdin(Stdio::null()).output())
            .await
            .unwrap()
            .unwrap();
        let _ = session.close().await;
        out
    });
    stop(router);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("configuration was refused") && err.contains("2 goals for 9 UAVs"), "{err}");
}
