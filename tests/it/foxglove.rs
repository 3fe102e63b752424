//! `decswarm run --foxglove`: Foxglove WebSocket clients (tokio-tungstenite speaking the
//! protocol by hand, as the viewers do), one for each subprotocol a viewer may offer,
//! connect to a realtime run while it flies, see the channels advertised, subscribe to
//! `/uav/0/state` and receive its messages.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::common::*;
use futures_util::{SinkExt, StreamExt};
use serde_json::{json, Value};
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::Message;

/// One viewer: connects offering `offer`, checks the subprotocol the server answers with,
/// subscribes to `/uav/0/state` and returns the first five states.
async fn watch(url: &str, offer: &str, answer: &str) -> Vec<Value> {
    let mut req = url.into_client_request().unwrap();
    req.headers_mut().insert("sec-websocket-protocol", offer.parse().unwrap());
    let (mut ws, resp) = tokio_tungstenite::connect_async(req).await.unwrap_or_else(|e| panic!("{offer}: {e}"));
    assert_eq!(resp.headers().get("sec-websocket-protocol").unwrap(), answer, "offered {offer}");
    let deadline = Instant::now() + Duration::from_secs(60);
    let (mut subscribed, mut topics, mut got) = (false, vec![], vec![]);
    while got.len() < 5 {
        assert!(Instant::now() < deadline, "{offer}: no states within a minute; advertised {topics:?}");
        let msg = tokio::time::timeout(Duration::from_secs(30), ws.next()).await.expect("silent server");
        match msg.expect("the server closed the connection").unwrap() {
            Message::Text(t) => {
                let v: Value = serde_json::from_str(&t).unwrap();
                if v["op"] != "advertise" {
                    continue;
                }
                for ch in v["channels"].as_array().unwrap() {
                    let topic = ch["topic"].as_str().unwrap().to_string();
                    if topic == "/uav/0/state" && !subscribed {
                        assert_eq!(ch["encoding"], "json");
                        assert_eq!(ch["schemaName"], "decswarm.UavState");
                        let sub = json!({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": ch["id"]}]});
                        ws.send(Message::Text(sub.to_string().into())).await.unwrap();
                        subscribed = true;
                    }
                    topics.push(topic);
                }
            }
            Message::Binary(b) => {
                // MessageData: opcode 1, subscription id (u32 LE), log time (u64 LE), payload
                assert_eq!(b[0], 1, "opcode");
                assert_eq!(u32::from_le_bytes(b[1..5].try_into().unwrap()), 7);
                let log_time = u64::from_le_bytes(b[5..13].try_into().unwrap());
                let v: Value = serde_json::from_slice(&b[13..]).unwrap();
                assert_eq!(log_time, v["tick"].as_u64().unwrap() * 500_000_000, "log time = tick × dt");
                got.push(v);
            }
            _ => {}
        }
    }
    assert!(topics.iter().any(|t| t == "/scene") && topics.iter().any(|t| t == "/metrics"), "{offer}: {topics:?}");
    got
}

/// Three viewers watch one realtime run at once: one offering `foxglove.sdk.v1` (the
/// Foxglove app), one offering only `foxglove.websocket.v1` (Lichtblick up to 1.21, older
/// Foxglove clients and libraries), and one offering both; each is answered with a name it
/// offered and receives UAV 0's states.
#[test]
fn viewers_offering_either_subprotocol_subscribe_to_a_uav_during_a_realtime_run() {
    let dir = tmpdir("foxglove");
    let (mut child, url) = realtime_run(&dir);

    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
    let viewers = rt.block_on(async {
        futures_util::future::join3(
            watch(&url, "foxglove.sdk.v1", "foxglove.sdk.v1"),
            watch(&url, "foxglove.websocket.v1", "foxglove.websocket.v1"),
            watch(&url, "foxglove.websocket.v1, foxglove.sdk.v1", "foxglove.sdk.v1"),
        )
        .await
    });
    for got in [viewers.0, viewers.1, viewers.2] {
        for v in &got {
            assert_eq!(v["id"], 0);
            assert!(v["x"].as_f64().is_some() && v["goal_x"].as_f64().is_some(), "{v}");
        }
        let ticks: Vec<u64> = got.iter().map(|v| v["tick"].as_u64().unwrap()).collect();
        assert!(ticks.windows(2).all(|w| w[1] > w[0]), "one state per tick, in order: {ticks:?}");
    }
    let status = child.wait().unwrap();
    assert!(status.success(), "{status:?}");
}

/// A 60-tick realtime run at speed 4 serving the live view on a free port: the child and
/// the viewer's URL. The child's stdout is drained on a thread.
fn realtime_run(dir: &std::path::Path) -> (std::process::Child, String) {
    let sc = variant("formation-circle.toml", dir, &[("max_ticks", "60")]);
    let out = dir.join("out");
    let mut child = Command::new(bin())
        .args(["run", sc.to_str().unwrap(), "--out", out.to_str().unwrap(), "--foxglove", "127.0.0.1:0"])
        .args(["--set", "clock=realtime", "--set", "speed=4"])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stdout.take().unwrap());
    let mut first = String::new();
    lines.read_line(&mut first).unwrap();
    assert!(first.starts_with("run "), "{first}");
    let mut second = String::new();
    lines.read_line(&mut second).unwrap();
    let url =
        second.trim().strip_prefix("foxglove ").unwrap_or_else(|| panic!("no foxglove line: {second}")).to_string();
    assert!(url.starts_with("ws://127.0.0.1:"), "{url}");
    std::thread::spawn(move || std::io::copy(&mut lines, &mut std::io::sink()));
    (child, url)
}

/// Foxglove's own client library, `@foxglove/ws-protocol` 0.8.0 from npm (pinned with its
/// lock in `tests/foxglove-client`; `tests/all.sh` installs it with `npm ci`), run by node
/// twice at once against one realtime run: once offering `foxglove.websocket.v1`, once
/// `foxglove.sdk.v1`. Each is answered with what it offered, sees every channel's schema
/// name, and receives every UAV's states, whose positions are the run's `ticks.csv`.
#[test]
fn foxglove_s_own_client_library_reads_the_run_s_positions_over_both_subprotocols() {
    let client = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/foxglove-client");
    if !client.join("node_modules/@foxglove/ws-protocol").is_dir() {
        let why = "tests/foxglove-client has no node_modules: run `npm ci --prefix tests/foxglove-client`";
        assert!(std::env::var("CI").is_err(), "{why} (tests/all.sh does)");
        use std::io::Write;
        let _ = writeln!(std::io::stderr(), "\n=== SKIPPED the ws-protocol client test: {why} ===\n");
        return;
    }
    let dir = tmpdir("foxglove-ws-protocol");
    let (mut child, url) = realtime_run(&dir);
    let clients: Vec<(&str, std::process::Child)> = ["foxglove.websocket.v1", "foxglove.sdk.v1"]
        .into_iter()
        .map(|proto| {
            let c = Command::new("node")
                .arg(client.join("client.js"))
                .args([url.as_str(), proto, "5"])
                .stdin(Stdio::null())
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap_or_else(|e| panic!("node: {e}"));
            (proto, c)
        })
        .collect();
    let outputs: Vec<(&str, String)> = clients
        .into_iter()
        .map(|(proto, c)| {
            let o = c.wait_with_output().unwrap();
            let err = String::from_utf8_lossy(&o.stderr);
            assert!(o.status.success(), "{proto}: {} {err}", o.status);
            (proto, String::from_utf8(o.stdout).unwrap())
        })
        .collect();
    let status = child.wait().unwrap();
    assert!(status.success(), "{status:?}");

    let ticks = Csv::read(&dir.join("out/ticks.csv"));
    let (tick, agent, x, y) = (ticks.col("tick"), ticks.col("agent"), ticks.col("x"), ticks.col("y"));
    let row = |k: u64, id: u64| {
        let who = format!("uav-{id}");
        let r = ticks.rows.iter().find(|r| r[tick] == k.to_string() && r[agent] == who);
        r.unwrap_or_else(|| panic!("no row of {who} at tick {k} in ticks.csv"))
    };
    for (proto, out) in outputs {
        let lines: Vec<Value> = out.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
        let schema = |topic: &str| {
            lines.iter().find(|l| l["channel"]["topic"] == topic).map(|l| l["channel"]["schemaName"].clone())
        };
        assert_eq!(schema("/scene"), Some(json!("foxglove.SceneUpdate")), "{proto}");
        assert_eq!(schema("/metrics"), Some(json!("decswarm.Metrics")), "{proto}");
        for i in 0..9 {
            assert_eq!(schema(&format!("/uav/{i}/state")), Some(json!("decswarm.UavState")), "{proto}: uav {i}");
        }
        let states: Vec<&Value> = lines.iter().filter(|l| l.get("state").is_some()).collect();
        assert!(states.len() >= 9 * 5, "{proto}: five states of each UAV, got {}", states.len());
        for l in states {
            let s = &l["state"];
            let (k, id) = (s["tick"].as_u64().unwrap(), s["id"].as_u64().unwrap());
            assert_eq!(l["topic"], format!("/uav/{id}/state"), "{proto}");
            assert_eq!(l["logTime"], (k * 500_000_000).to_string(), "{proto}: log time = tick × dt");
            let r = row(k, id);
            for (name, col) in [("x", x), ("y", y)] {
                let (got, want) = (s[name].as_f64().unwrap(), r[col].parse::<f64>().unwrap());
                // ticks.csv writes positions to the micrometre.
                assert!((got - want).abs() <= 1e-6, "{proto}: uav {id} tick {k} {name}: {got} against {want}");
            }
        }
    }
}

/// A realtime run serving the live view on `addr`, its file descriptors limited to
/// `nofile`: the child, the viewer's URL, and its stderr (read on a thread to the end).
fn live_run(
    dir: &std::path::Path,
    addr: &str,
    ticks: &str,
    nofile: u64,
) -> (std::process::Child, String, std::sync::mpsc::Receiver<String>) {
    use std::os::unix::process::CommandExt;
    let sc = variant("formation-circle.toml", dir, &[("max_ticks", ticks), ("formation.stop_on_arrival", "false")]);
    let out = dir.join("out");
    let mut cmd = Command::new(bin());
    cmd.args(["run", sc.to_str().unwrap(), "--out", out.to_str().unwrap(), "--foxglove", addr])
        .args(["--set", "clock=realtime", "--set", "speed=4"])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    // SAFETY: setrlimit is async-signal-safe; the closure touches nothing else.
    unsafe {
        cmd.pre_exec(move || {
            let lim = libc::rlimit { rlim_cur: nofile, rlim_max: nofile };
            if libc::setrlimit(libc::RLIMIT_NOFILE, &lim) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    let mut child = cmd.spawn().unwrap();
    let mut lines = BufReader::new(child.stdout.take().unwrap());
    let (mut first, mut second) = (String::new(), String::new());
    lines.read_line(&mut first).unwrap();
    lines.read_line(&mut second).unwrap();
    let url =
        second.trim().strip_prefix("foxglove ").unwrap_or_else(|| panic!("no foxglove line: {second}")).to_string();
    std::thread::spawn(move || std::io::copy(&mut lines, &mut std::io::sink()));
    let mut err = child.stderr.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let mut s = String::new();
        let _ = std::io::Read::read_to_string(&mut err, &mut s);
        let _ = tx.send(s);
    });
    (child, url, rx)
}

/// The resident memory of a process, in MB.
fn rss_mb(pid: u32) -> f64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    let kb: f64 =
        status.lines().find(|l| l.starts_with("VmRSS:")).unwrap().split_whitespace().nth(1).unwrap().parse().unwrap();
    kb / 1024.0
}

/// A viewer that handshakes, subscribes to every channel the server advertises, and then
/// never reads again.
async fn slow_reader(
    url: String,
) -> Result<tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>, String> {
    let mut req = url.as_str().into_client_request().unwrap();
    req.headers_mut().insert("sec-websocket-protocol", "foxglove.sdk.v1".parse().unwrap());
    let (mut ws, _) = tokio_tungstenite::connect_async(req).await.map_err(|e| format!("handshake: {e}"))?;
    let msg = tokio::time::timeout(Duration::from_secs(10), async {
        loop {
            match ws.next().await {
                None => return Err("closed".to_string()),
                Some(Err(e)) => return Err(e.to_string()),
                Some(Ok(Message::Text(t))) => {
                    let v: Value = serde_json::from_str(&t).map_err(|e| e.to_string())?;
                    if v["op"] == "advertise" {
                        return Ok(v);
                    }
                }
                Some(Ok(_)) => continue,
            }
        }
    })
    .await
    .map_err(|_| "no advertise within 10 s".to_string())??;
    let subs: Vec<Value> = msg["channels"]
        .as_array()
        .ok_or("no channels")?
        .iter()
        .enumerate()
        .map(|(i, ch)| json!({"id": i, "channelId": ch["id"]}))
        .collect();
    ws.send(Message::Text(json!({"op": "subscribe", "subscriptions": subs}).to_string().into()))
        .await
        .map_err(|e| e.to_string())?;
    Ok(ws)
}

/// Waits (up to 60 s) until the live view completes a handshake again, then watches five
/// states as a new viewer.
fn served_again(rt: &tokio::runtime::Runtime, url: &str) {
    let t0 = Instant::now();
    rt.block_on(async {
        loop {
            let mut req = url.into_client_request().unwrap();
            req.headers_mut().insert("sec-websocket-protocol", "foxglove.sdk.v1".parse().unwrap());
            match tokio_tungstenite::connect_async(req).await {
                Ok(_) => break,
                Err(e) => assert!(t0.elapsed() < Duration::from_secs(60), "not served again within 60 s: {e}"),
            }
            tokio::time::sleep(Duration::from_millis(500)).await;
        }
    });
    assert_eq!(rt.block_on(watch(url, "foxglove.sdk.v1", "foxglove.sdk.v1")).len(), 5);
}

/// Ends a realtime run with SIGINT, as a user's Ctrl-C: it stops its swarm and writes what
/// it has. Returns its stderr.
fn interrupt(
    mut child: std::process::Child,
    out: &std::path::Path,
    stderr: std::sync::mpsc::Receiver<String>,
) -> String {
    // SAFETY: a signal to the child this test started.
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    let _ = child.wait().unwrap();
    let err = stderr.recv().unwrap();
    assert!(out.join("summary.json").is_file(), "the interrupted run wrote its summary: {err}");
    err
}

/// Two attacks that once shut the live view for good, against a realtime run whose
/// orchestrator has 64 file descriptors (it holds about 40 of them itself): connections
/// held open until the kernel's backlog is full, far more than it has descriptors, so that
/// `accept` fails; then a client that sends its handshake a byte a second. After each, a
/// new viewer is served.
#[test]
fn the_live_view_outlives_a_descriptor_flood_and_a_slowloris() {
    use std::io::{Read, Write};
    let dir = tmpdir("foxfds");
    let (child, url, stderr) = live_run(&dir, "127.0.0.1:0", "4000", 64);
    let addr: std::net::SocketAddr = url.trim_start_matches("ws://").trim_end_matches('/').parse().unwrap();
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();

    // Until the kernel's backlog is full too (a connect then waits on SYN retries).
    let idle: Vec<std::net::TcpStream> =
        (0..2000).map_while(|_| std::net::TcpStream::connect_timeout(&addr, Duration::from_millis(500)).ok()).collect();
    assert!(idle.len() > 64, "{} connections held", idle.len());
    std::thread::sleep(Duration::from_secs(1));
    drop(idle);
    served_again(&rt, &url);

    // Slowloris: a byte a second of a handshake is cut off (HANDSHAKE is 5 s).
    let mut slow = std::net::TcpStream::connect(addr).unwrap();
    slow.set_read_timeout(Some(Duration::from_secs(1))).unwrap();
    let head = b"GET / HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\n";
    let mut cut = false;
    for b in head.iter().cycle().take(60) {
        if slow.write_all(&[*b]).is_err() {
            cut = true;
            break;
        }
        // Waits a second for the door to close.
        match slow.read(&mut [0u8; 1]) {
            Ok(0) => cut = true,
            Err(e) if !matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => cut = true,
            _ => {}
        }
        if cut {
            break;
        }
    }
    assert!(cut, "a client sending a byte a second was held for a minute");
    served_again(&rt, &url);

    let err = interrupt(child, &dir.join("out"), stderr);
    assert!(err.contains("accept failed") && err.contains("Too many open files"), "the flood was logged: {err}");
}

/// 100 viewers that subscribe to every channel and never read: 32 are admitted
/// (MAX_CLIENTS), the orchestrator's memory stays bounded while they hang, and a new
/// viewer is served once they go.
#[test]
fn a_hundred_viewers_that_never_read_leave_memory_bounded() {
    let dir = tmpdir("foxslow");
    let (child, url, stderr) = live_run(&dir, "127.0.0.1:0", "4000", 4096);
    let pid = child.id();
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
    std::thread::sleep(Duration::from_secs(2));
    let before = rss_mb(pid);
    let readers = rt.block_on(futures_util::future::join_all((0..100).map(|_| slow_reader(url.clone()))));
    let admitted = readers.iter().filter(|r| r.is_ok()).count();
    assert_eq!(admitted, 32, "the newest beyond 32 are refused");
    // The run goes on; the queues of the silent viewers fill and then drop.
    let mut peak = before;
    for _ in 0..20 {
        std::thread::sleep(Duration::from_secs(1));
        peak = peak.max(rss_mb(pid));
    }
    drop(readers);
    served_again(&rt, &url);
    eprintln!("live view: {admitted} of 100 silent viewers admitted; orchestrator RSS {before:.0} MB before, peak {peak:.0} MB over 20 s with them");
    assert!(peak - before < 64.0, "memory grew from {before:.0} to {peak:.0} MB");
    interrupt(child, &dir.join("out"), stderr);
}

#[test]
fn a_bad_foxglove_address_exits_2_naming_it() {
    let (code, _, err) = decswarm(&["run", launch("formation-circle.toml").to_str().unwrap(), "--foxglove", "nowhere"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--foxglove nowhere"), "{err}");
}

/// A live-view port another process holds is refused before the run starts: exit 2,
/// naming the address and the `:0` that picks a free port, and nothing written.
#[test]
fn a_busy_live_view_port_is_refused_before_anything_starts() {
    let dir = tmpdir("foxbusy");
    let held = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = held.local_addr().unwrap().to_string();
    let out = dir.join("out");
    let (code, _, stderr) = decswarm(&[
        "run",
        launch("formation-circle.toml").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--foxglove",
        &addr,
    ]);
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains(&addr) && stderr.contains("--foxglove 127.0.0.1:0"), "{stderr}");
    assert!(!out.exists(), "nothing written");
    drop(held);
}
