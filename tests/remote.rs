//! Agents that join from elsewhere: `--remote`, the join timeout, an external router, and
//! user/password authentication. Real processes and real Zenoh sessions on loopback.

mod common;

use std::process::{Command, Stdio};
use std::time::Duration;

use common::*;

const T: Duration = Duration::from_secs(120);

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

#[test]
fn a_remote_agent_joins_by_run_id_and_endpoint_alone() {
    let dir = tmpdir("remote");
    let sc = variant("formation-circle.toml", &dir, &[("max_ticks", "40")]);
    let out = dir.join("out");
    let mut orch = start_with(&sc, &out, &["--remote", "uav:7-8", "--run-id", "joinme"]);
    let (run_id, endpoint) = run_id_and_endpoint(&first_line(&mut orch));
    assert_eq!(run_id, "joinme");
    let agents: Vec<_> = [7, 8]
        .iter()
        .map(|id| {
            Command::new(bin())
                .args(["agent", "uav", "--id", &id.to_string(), "--run", &run_id, "--connect", &endpoint])
                .stdin(Stdio::null())
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .unwrap()
        })
        .collect();
    let f = wait(orch, &out, T);
    assert_eq!(f.code, 0, "{}", f.stderr);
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

/// A `decswarm router` on a free loopback port, up: the child and its endpoint.
fn plain_router() -> (std::process::Child, String) {
    let ep = format!("tcp/127.0.0.1:{}", free_port());
    let mut router = Command::new(bin())
        .args(["router", "--listen", &ep])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    assert!(first_line(&mut router).starts_with("router "), "the router is up");
    (router, ep)
}

#[test]
fn a_run_works_through_an_external_router() {
    let dir = tmpdir("extrouter");
    let (mut router, ep) = plain_router();
    let sc = variant("formation-circle.toml", &dir, &[("max_ticks", "40")]);
    let out = dir.join("out");
    let f = wait(start_with(&sc, &out, &["--connect", &ep]), &out, T);
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(router.id() as i32, libc::SIGTERM) };
    let _ = router.wait();
    assert_eq!(f.code, 0, "{}", f.stderr);
    assert!(f.stdout.contains(&format!("at {ep}")), "{}", f.stdout);
    assert_eq!(f.summary().ticks, 40);
}

#[test]
fn without_the_password_an_agent_cannot_join_nor_inject() {
    let dir = tmpdir("auth");
    std::fs::write(dir.join("users.txt"), "decswarm:s3cret\n").unwrap();
    let router_cfg = dir.join("router.json5");
    std::fs::write(
        &router_cfg,
        format!(
            "{{ transport: {{ auth: {{ usrpwd: {{ user: \"decswarm\", password: \"s3cret\", dictionary_file: \"{}\" }} }} }} }}\n",
            dir.join("users.txt").display()
        ),
    )
    .unwrap();
    let wrong = dir.join("wrong.json5");
    std::fs::write(&wrong, "{ transport: { auth: { usrpwd: { user: \"decswarm\", password: \"guess\" } } } }\n")
        .unwrap();
    let right = dir.join("right.json5");
    std::fs::write(&right, "{ transport: { auth: { usrpwd: { user: \"decswarm\", password: \"s3cret\" } } } }\n")
        .unwrap();

    let sc = variant("formation-circle.toml", &dir, &[]);
    let out = dir.join("out");
    let cfg = router_cfg.to_str().unwrap();
    let mut orch = start_with(
        &sc,
        &out,
        &["--zenoh-config", cfg, "--remote", "uav:8", "--join-timeout", "8", "--run-id", "authrun"],
    );
    let (run_id, endpoint) = run_id_and_endpoint(&first_line(&mut orch));
    // The wrong password: the session is refused, so the agent never joins.
    let agent = Command::new(bin())
        .args(["agent", "uav", "--id", "8", "--run", &run_id, "--connect", &endpoint, "--join-timeout", "2"])
        .args(["--zenoh-config", wrong.to_str().unwrap()])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    assert!(!agent.status.success(), "an agent with a wrong password exits with an error");
    // Nor can anyone inject without the credentials, or with wrong ones.
    for extra in [vec![], vec!["--zenoh-config", wrong.to_str().unwrap()]] {
        let mut args = vec!["inject", "kill", "uav-0", "--run", &run_id, "--connect", &endpoint];
        args.extend(extra);
        let (code, _, stderr) = decswarm(&args);
        assert_eq!(code, 2, "inject without the password is refused: {stderr}");
        assert!(stderr.contains("cannot reach"), "the session itself is refused: {stderr}");
    }
    // With the password, inject reaches the run (which has not started: uav-8 is missing).
    let (code, _, stderr) = decswarm(&[
        "inject",
        "kill",
        "uav-1",
        "--run",
        &run_id,
        "--connect",
        &endpoint,
        "--zenoh-config",
        right.to_str().unwrap(),
    ]);
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains("has not started yet") && stderr.contains("uav-8"), "{stderr}");
    let f = wait(orch, &out, T);
    assert_eq!(f.code, 2, "the run reports the agent missing: {}", f.stderr);
    assert!(f.stderr.contains("uav-8"), "{}", f.stderr);
    let events = std::fs::read_to_string(out.join("events.jsonl")).unwrap();
    assert!(!events.contains("\"kill\""), "no kill got through: {events}");
    assert!(processes_with("authrun").is_empty());
}

#[test]
fn an_agent_refuses_a_config_reply_that_does_not_fit_its_scenario() {
    use decswarm_core::scenario::Scenario;
    use decswarm_proto::{encode, ConfigReply, Keys};
    let (mut router, ep) = plain_router();
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build().unwrap();
    let out = rt.block_on(async {
        // A real zenoh client that answers `config` with two goals for nine UAVs.
        let net = decswarm_net::ConnectArgs { connect: vec![ep.clone()], ..Default::default() };
        let session = decswarm_net::open(decswarm_net::config(&net, "client").unwrap()).await.unwrap();
        let keys = Keys::new("badconfig");
        let text = std::fs::read_to_string(launch("formation-circle.toml")).unwrap();
        let sc = Scenario::from_toml_str(&text).unwrap();
        let reply =
            ConfigReply { scenario_toml: sc.to_toml(), goals: vec![[0.0, 0.0]; 2], observes: vec![], edges: vec![] };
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
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(router.id() as i32, libc::SIGTERM) };
    let _ = router.wait();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("configuration was refused") && err.contains("2 goals for 9 UAVs"), "{err}");
}
