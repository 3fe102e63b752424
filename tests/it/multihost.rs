//! One experiment across three hosts. The test builds its own network: three network
//! namespaces, A joined to B and to C by veth pairs, each host with its own address. The
//! orchestrator, the world and UAVs 0–2 run in A; UAVs 3–5 in B and 6–8 in C connect to
//! A's endpoint as remote agents. A second run cuts C off mid-run with nft drop rules. A
//! second test spreads 102 UAVs over the three hosts, each host with its own `decswarm
//! router` and its UAVs connected to it, and cuts C off too.
//!
//! Every link is TLS (`tls/…` endpoints, certificates made here with rcgen: a CA and a
//! server certificate for A's addresses), and the runs are closed: each remote agent logs
//! in with its own credentials from the run's `access/` directory, which travel inside TLS.
//!
//! It needs root (CAP_NET_ADMIN), `ip` (iproute2) and `nft` (nftables); `.ci/run`
//! installs them and sets CI=true. Without them the test prints that it was skipped and
//! why; with CI=true it fails instead.

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use crate::common::*;

/// A's address towards B is 10.77.1.1, B is 10.77.1.2; towards C 10.77.2.1, C is 10.77.2.2.
/// The addresses live only inside this test's namespaces, so concurrent runs do not clash;
/// the namespace and veth names carry the test's pid.
struct Hosts {
    ns: [String; 3],
}

/// What the namespace tests need, or why they cannot run here.
fn prerequisites() -> Result<(), String> {
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        return Err("it is not running as root (network namespaces need CAP_NET_ADMIN)".into());
    }
    for (tool, arg, package) in [("ip", "-V", "iproute2"), ("nft", "--version", "nftables")] {
        match Command::new(tool).arg(arg).output() {
            Ok(o) if o.status.success() => {}
            _ => return Err(format!("`{tool}` is missing (Debian package {package})")),
        }
    }
    Ok(())
}

/// The hosts, or None when this machine cannot make them. Then the test is skipped, loudly;
/// with CI=true it fails instead, since CI must run it (`.ci/run` installs what it needs).
fn hosts_or_skip(tag: &str, test: &str) -> Option<Hosts> {
    match prerequisites() {
        Ok(()) => Some(Hosts::new(tag)),
        Err(why) if std::env::var("CI").is_ok_and(|v| v == "true") => {
            panic!("{test} cannot run: {why}; with CI=true the namespace tests are required")
        }
        Err(why) => {
            // Straight to stderr: libtest hides what a passing test prints with eprintln!.
            use std::io::Write;
            let _ = writeln!(
                std::io::stderr(),
                "\n=== SKIPPED {test}: {why}. It needs root, iproute2 and nftables; run it as root, or set CI=true to make it required. ===\n"
            );
            None
        }
    }
}

impl Hosts {
    fn new(tag: &str) -> Hosts {
        let id = format!("{}{tag}", std::process::id() % 100_000);
        let h = Hosts { ns: [format!("dsA{id}"), format!("dsB{id}"), format!("dsC{id}")] };
        if let Err(e) = h.build(&id) {
            panic!(
                "cannot build the test network ({e}). This test needs root (CAP_NET_ADMIN) and iproute2's `ip`; \
                 it makes network namespaces and veth pairs of its own."
            );
        }
        h
    }

    fn build(&self, id: &str) -> Result<(), String> {
        for n in &self.ns {
            sh(&["ip", "netns", "add", n])?;
            sh(&["ip", "-n", n, "link", "set", "lo", "up"])?;
        }
        for (peer, subnet) in [(1usize, 1), (2, 2)] {
            let (a, b) = (format!("va{peer}{id}"), format!("vb{peer}{id}"));
            sh(&["ip", "link", "add", &a, "type", "veth", "peer", "name", &b])?;
            sh(&["ip", "link", "set", &a, "netns", &self.ns[0]])?;
            sh(&["ip", "link", "set", &b, "netns", &self.ns[peer]])?;
            sh(&["ip", "-n", &self.ns[0], "addr", "add", &format!("10.77.{subnet}.1/24"), "dev", &a])?;
            sh(&["ip", "-n", &self.ns[peer], "addr", "add", &format!("10.77.{subnet}.2/24"), "dev", &b])?;
            sh(&["ip", "-n", &self.ns[0], "link", "set", &a, "up"])?;
            sh(&["ip", "-n", &self.ns[peer], "link", "set", &b, "up"])?;
        }
        Ok(())
    }

    fn cmd(&self, host: usize, args: &[&str]) -> Command {
        let mut c = Command::new("ip");
        c.args(["netns", "exec", &self.ns[host], bin()]).args(args);
        c
    }

    /// Cuts a host off: nft drop rules on everything in and out of its namespace.
    fn cut_off(&self, host: usize) {
        for rule in [
            vec!["nft", "add", "table", "inet", "dscut"],
            vec!["nft", "add", "chain", "inet", "dscut", "in", "{ type filter hook input priority 0 ; policy drop ; }"],
            vec![
                "nft",
                "add",
                "chain",
                "inet",
                "dscut",
                "out",
                "{ type filter hook output priority 0 ; policy drop ; }",
            ],
        ] {
            let mut args = vec!["ip", "netns", "exec", self.ns[host].as_str()];
            args.extend(rule);
            sh(&args).unwrap_or_else(|e| panic!("cannot cut host {host} off ({e}); the test needs nftables' `nft`"));
        }
    }

    fn pids(&self, host: usize) -> Vec<u32> {
        let o = Command::new("ip").args(["netns", "pids", &self.ns[host]]).output().unwrap();
        String::from_utf8_lossy(&o.stdout).split_whitespace().filter_map(|p| p.parse().ok()).collect()
    }

    /// Waits until no process is left in any namespace; returns what is left otherwise.
    fn wait_empty(&self, timeout: Duration) -> Vec<(String, u32)> {
        let start = Instant::now();
        loop {
            let left: Vec<(String, u32)> =
                (0..3).flat_map(|h| self.pids(h).into_iter().map(move |p| (self.ns[h].clone(), p))).collect();
            if left.is_empty() || start.elapsed() > timeout {
                return left;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        // Only processes inside this test's own namespaces, by pid.
        for h in 0..3 {
            for p in self.pids(h) {
                // SAFETY: kill(2) on a process in a namespace this test made.
                unsafe { libc::kill(p as i32, libc::SIGKILL) };
            }
        }
        for n in &self.ns {
            let _ = sh(&["ip", "netns", "del", n]);
        }
    }
}

/// The hosts' zenoh configuration: a short lease, and TLS with a CA and a certificate for
/// A's addresses (and loopback, for A's own children), made for this test.
fn tls_config(dir: &Path) -> String {
    use rcgen::{BasicConstraints, CertificateParams, DnType, IsCa, KeyPair, SanType};
    let ca_key = KeyPair::generate().unwrap();
    let mut ca = CertificateParams::new(Vec::<String>::new()).unwrap();
    ca.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    ca.distinguished_name.push(DnType::CommonName, "decswarm multihost test CA");
    let ca = ca.self_signed(&ca_key).unwrap();
    let key = KeyPair::generate().unwrap();
    let mut server = CertificateParams::new(vec!["localhost".to_string()]).unwrap();
    for ip in ["10.77.1.1", "10.77.2.1", "127.0.0.1"] {
        server.subject_alt_names.push(SanType::IpAddress(ip.parse().unwrap()));
    }
    server.distinguished_name.push(DnType::CommonName, "decswarm host A");
    let server = server.signed_by(&key, &ca, &ca_key).unwrap();
    let files = [("ca.crt", ca.pem()), ("server.crt", server.pem()), ("server.key", key.serialize_pem())];
    for (name, pem) in &files {
        std::fs::write(dir.join(name), pem).unwrap();
    }
    let path = |n: &str| dir.join(n).display().to_string();
    let p = dir.join("tls.json5");
    let cfg = format!(
        "{{ transport: {{ link: {{ tx: {{ lease: 2000, keep_alive: 4 }}, tls: {{ listen_private_key: \"{}\", \
         listen_certificate: \"{}\", root_ca_certificate: \"{}\" }} }} }} }}\n",
        path("server.key"),
        path("server.crt"),
        path("ca.crt")
    );
    std::fs::write(&p, cfg).unwrap();
    p.display().to_string()
}

/// Waits for a closed run's access directory (written before its router opens).
fn wait_access(out: &Path) {
    let start = Instant::now();
    while !out.join("access").join("users.txt").exists() {
        assert!(start.elapsed() < Duration::from_secs(30), "the run wrote no access directory in {}", out.display());
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Waits for every child to exit; false if one is still running after `timeout`.
fn wait_all(children: &mut [Child], timeout: Duration) -> bool {
    let start = Instant::now();
    while start.elapsed() < timeout {
        if children.iter_mut().all(|c| matches!(c.try_wait(), Ok(Some(_)))) {
            return true;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    false
}

/// Starts the remote UAVs: ids 3–5 in B, 6–8 in C, each with the TLS configuration and its
/// own credentials from the run's access directory; their stderr goes to `dir`.
fn remote_uavs(h: &Hosts, run_id: &str, zcfg: &str, out: &Path, dir: &Path) -> Vec<Child> {
    wait_access(out);
    let mut v = vec![];
    for id in 3..9 {
        let (host, a) = if id < 6 { (1, "10.77.1.1") } else { (2, "10.77.2.1") };
        let ep = format!("tls/{a}:{}", port());
        let ids = id.to_string();
        let me = creds(out, &format!("uav-{id}"));
        let c = h
            .cmd(host, &["agent", "uav", "--id", &ids, "--run", run_id, "--connect", &ep, "--zenoh-config", zcfg])
            .args(["--zenoh-config", &me])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(dir.join(format!("{run_id}-uav-{id}.log"))).unwrap())
            .spawn()
            .unwrap();
        v.push(c);
    }
    v
}

/// The router's port inside host A. Nothing else lives in that namespace, so any port is
/// free there; it is derived from the pid only so that no port number is written down.
fn port() -> u16 {
    20_000 + (std::process::id() % 20_000) as u16
}

fn orchestrator(h: &Hosts, sc: &Path, out: &Path, run_id: &str, zcfg: &str) -> Child {
    let listen = format!("tls/0.0.0.0:{}", port());
    h.cmd(
        0,
        &[
            "run",
            sc.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--run-id",
            run_id,
            "--listen",
            &listen,
            "--remote",
            "uav:3-8",
            "--zenoh-config",
            zcfg,
        ],
    )
    .stdin(Stdio::null())
    .stdout(Stdio::piped())
    .stderr(Stdio::piped())
    .spawn()
    .unwrap()
}

/// The keys of a run's summary.json, as the file has them.
fn key_set(out: &Path) -> Vec<String> {
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let mut k: Vec<String> = v.as_object().unwrap().keys().cloned().collect();
    k.sort();
    k
}

#[test]
fn a_formation_across_three_hosts_completes_and_survives_cutting_one_off() {
    let Some(h) = hosts_or_skip("f", "a_formation_across_three_hosts_completes_and_survives_cutting_one_off") else {
        return;
    };
    let dir = tmpdir("multihost");
    let zcfg = tls_config(&dir);

    // A local run, for the shape of summary.json.
    let local_sc = variant("formation-circle.toml", &dir, &[("max_ticks", "30")]);
    let local = run(&local_sc, &dir.join("local"), Duration::from_secs(60));
    local.assert_ok();

    // Run 1: 9 UAVs on three hosts, to the formation.
    let sc = variant("formation-circle.toml", &dir, &[]);
    let out = dir.join("spread");
    let orch = orchestrator(&h, &sc, &out, "spread1", &zcfg);
    let mut agents = remote_uavs(&h, "spread1", &zcfg, &out, &dir);
    let f = wait(orch, &out, Duration::from_secs(120));
    f.assert_ok();
    assert!(f.stdout.contains(&format!("at tls/0.0.0.0:{}", port())), "the run listens on TLS only: {}", f.stdout);
    let s = f.summary();
    assert!(s.t_f_s.is_some(), "the spread swarm arrives: {s:?}");
    assert!(s.deaths.is_empty(), "{s:?}");
    assert_eq!(key_set(&out), key_set(&local.out), "summary.json has the shape of a local run's");
    let csv = std::fs::read_to_string(out.join("ticks.csv")).unwrap();
    assert_eq!(csv.lines().count() as u64, 1 + 9 * s.ticks, "all 9 UAVs in every tick");
    assert!(wait_all(&mut agents, Duration::from_secs(15)), "the remote agents exit after the run's stop");
    let left = h.wait_empty(Duration::from_secs(10));
    assert!(left.is_empty(), "processes left after run 1: {left:?}");

    // Run 2: cut host C off mid-run with nft drop rules.
    let sc = variant("formation-circle.toml", &dir, &[("max_ticks", "200"), ("formation.stop_on_arrival", "false")]);
    let out = dir.join("cut");
    let orch = orchestrator(&h, &sc, &out, "spread2", &zcfg);
    let mut agents = remote_uavs(&h, "spread2", &zcfg, &out, &dir);
    wait_rows(&out, 9 * 20, Duration::from_secs(60));
    h.cut_off(2);
    let cut_at = std::fs::read_to_string(out.join("ticks.csv")).unwrap().lines().count() / 9;
    let f = wait(orch, &out, Duration::from_secs(180));
    f.assert_ok();
    let s = f.summary();
    let mut dead: Vec<String> = s.deaths.iter().map(|d| d.id.to_string()).collect();
    dead.sort();
    assert_eq!(dead, ["uav-6", "uav-7", "uav-8"], "A sees C's agents die: {s:?}");
    let events = std::fs::read_to_string(out.join("events.jsonl")).unwrap();
    for id in ["uav-6", "uav-7", "uav-8"] {
        assert!(
            events.lines().any(|l| l.contains("\"death\"") && l.contains(id)),
            "{id}'s death is in events.jsonl: {events}"
        );
    }
    assert_eq!(s.ticks, 200, "the survivors run on to the end: {s:?}");
    let csv = std::fs::read_to_string(out.join("ticks.csv")).unwrap();
    let last = csv.lines().filter(|l| l.starts_with("199,")).count();
    assert_eq!(last, 6, "six survivors at the last tick (cut near tick {cut_at})");
    assert!(wait_all(&mut agents, Duration::from_secs(30)), "every remote agent exits, the cut-off ones too");
    let left = h.wait_empty(Duration::from_secs(15));
    assert!(left.is_empty(), "processes left in the namespaces: {left:?}");
}

/// 102 UAVs over the three hosts, a `decswarm router` on B and on C with that host's UAVs
/// connected to it, and only the routers crossing the network (TLS from B and C to A). A
/// runs the orchestrator (which hosts its router), the world and UAVs 0–33; B runs 34–67,
/// C 68–101. Mid-run C is cut off: A records C's 34 deaths, the 68 survivors run on to the
/// end, and no process is left.
#[test]
fn a_hundred_uavs_across_three_hosts_each_with_its_router_survive_cutting_one_off() {
    let test = "a_hundred_uavs_across_three_hosts_each_with_its_router_survive_cutting_one_off";
    let Some(h) = hosts_or_skip("h", test) else {
        return;
    };
    let dir = tmpdir("multihost-100");
    let zcfg = tls_config(&dir);
    const N: usize = 102;
    let count = N.to_string();
    let sc = variant(
        "formation-circle.toml",
        &dir,
        &[
            ("count", &count),
            ("start", "{ center = [0.0, 0.0], size = [300.0, 300.0], min_separation = 15.0 }"),
            ("radius", "300.0"),
            ("max_ticks", "160"),
            ("formation.stop_on_arrival", "false"),
        ],
    );
    let out = dir.join("run");
    let listen = format!("tls/0.0.0.0:{}", port());
    let remote = format!("uav:{}-{}", N / 3, N - 1);
    let orch = h
        .cmd(
            0,
            &[
                "run",
                sc.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
                "--run-id",
                "spread100",
                "--listen",
                &listen,
                "--remote",
                &remote,
                "--zenoh-config",
                &zcfg,
                "--join-timeout",
                "120",
            ],
        )
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_access(&out);
    let access = out.join("access");
    // One router per remote host, on its loopback, logged in to A's router over TLS.
    let local_ep = format!("tcp/127.0.0.1:{}", port());
    let mut routers = vec![];
    for (host, a) in [(1, "10.77.1.1"), (2, "10.77.2.1")] {
        let up = format!("tls/{a}:{}", port());
        let r = h
            .cmd(host, &["router", "--listen", &local_ep, "--connect", &up, "--access"])
            .arg(&access)
            .args(["--zenoh-config", &zcfg])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(std::fs::File::create(dir.join(format!("router-{host}.log"))).unwrap())
            .spawn()
            .unwrap();
        routers.push(r);
    }
    for r in routers.iter_mut() {
        let line = first_line(r);
        assert!(line.starts_with("router ") && line.contains("listening on"), "{line}");
    }
    let mut agents = vec![];
    for id in N / 3..N {
        let host = if id < 2 * N / 3 { 1 } else { 2 };
        let (ids, me) = (id.to_string(), creds(&out, &format!("uav-{id}")));
        let c = h
            .cmd(host, &["agent", "uav", "--id", &ids, "--run", "spread100", "--connect", &local_ep])
            .args(["--zenoh-config", &me])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(dir.join(format!("uav-{id}.log"))).unwrap())
            .spawn()
            .unwrap();
        agents.push(c);
    }
    wait_rows(&out, N * 20, Duration::from_secs(120));
    h.cut_off(2);
    let cut_at = std::fs::read_to_string(out.join("ticks.csv")).unwrap().lines().count() / N;
    let f = wait(orch, &out, Duration::from_secs(240));
    f.assert_ok();
    let s = f.summary();
    let mut dead: Vec<String> = s.deaths.iter().map(|d| d.id.to_string()).collect();
    dead.sort();
    let mut want: Vec<String> = (2 * N / 3..N).map(|i| format!("uav-{i}")).collect();
    want.sort();
    assert_eq!(dead, want, "A sees C's 34 agents die: {s:?}");
    assert_eq!(s.ticks, 160, "the survivors run on to the end: {s:?}");
    let csv = std::fs::read_to_string(out.join("ticks.csv")).unwrap();
    let at = |k: u64| csv.lines().filter(|l| l.starts_with(&format!("{k},"))).count();
    assert_eq!(at(10), N, "all {N} UAVs fly before the cut (near tick {cut_at})");
    assert_eq!(at(159), 2 * N / 3, "the 68 survivors at the last tick");
    eprintln!(
        "{N} UAVs on three hosts: {:.1} ticks/s, cut near tick {cut_at}, {} late subscriptions",
        s.ticks_per_s, s.late_subscriptions
    );
    assert!(wait_all(&mut agents, Duration::from_secs(30)), "every remote agent exits, the cut-off ones too");
    // The host routers serve until they are told to stop.
    for r in &routers {
        // SAFETY: kill(2) on a child this test started.
        unsafe { libc::kill(r.id() as i32, libc::SIGTERM) };
    }
    assert!(wait_all(&mut routers, Duration::from_secs(15)), "the host routers stop on SIGTERM");
    let left = h.wait_empty(Duration::from_secs(15));
    assert!(left.is_empty(), "processes left in the namespaces: {left:?}");
}
