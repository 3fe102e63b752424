//! Breaking a running swarm on purpose: scenario faults, `decswarm inject`, link faults
//! enforced by the receivers' link filters, and a hostile flood. Real processes, real
//! Zenoh, real signals.

use std::process::{Command, Stdio};
use std::time::Duration;

use crate::common::*;
use decswarm_core::ids::EndReason;

const T: Duration = Duration::from_secs(120);

/// ticks.csv rows as (tick, agent, neighbours).
fn neighbour_rows(out: &std::path::Path) -> Vec<(u64, String, Vec<String>)> {
    let csv = Csv::read(&out.join("ticks.csv"));
    let col = csv.col("neighbours");
    csv.rows
        .iter()
        .map(|f| {
            let n = f[col].split(';').filter(|s| !s.is_empty()).map(|s| format!("uav-{s}")).collect();
            (f[0].parse().unwrap(), f[2].to_string(), n)
        })
        .collect()
}

#[test]
fn link_down_between_mutual_nearest_neighbours_makes_each_pick_another() {
    let dir = tmpdir("linkdown");
    let base = variant("formation-circle.toml", &dir, &[("max_ticks", "25")]);
    let f = run(&base, &dir.join("base"), T);
    f.assert_ok();
    let rows = neighbour_rows(&f.out);
    let at = |k: u64, a: &str| rows.iter().find(|r| r.0 == k && r.1 == a).map(|r| r.2.clone()).unwrap_or_default();
    let (a, b) = (0..9)
        .map(|i| format!("uav-{i}"))
        .find_map(|a| {
            let n = at(20, &a);
            (n.len() == 1 && at(20, &n[0]) == vec![a.clone()]).then(|| (a, n[0].clone()))
        })
        .expect("some pair is mutually nearest at tick 20");
    let faults = format!("\n[[faults]]\nat_tick = 20\nkind = \"link_down\"\nlink = [\"{a}\", \"{b}\"]\n");
    let sc = with_faults("formation-circle.toml", &dir, &[("max_ticks", "60")], &faults);
    let g = run(&sc, &dir.join("cut"), T);
    g.assert_ok();
    let cut = neighbour_rows(&g.out);
    // Up to the fault the runs agree; from it on neither hears the other.
    assert_eq!(
        cut.iter().filter(|r| r.0 < 20).collect::<Vec<_>>(),
        rows.iter().filter(|r| r.0 < 20).collect::<Vec<_>>()
    );
    for (k, who, n) in cut.iter().filter(|r| r.0 >= 20) {
        if who == &a {
            assert!(!n.contains(&b), "tick {k}: {a} still uses {b}");
        }
        if who == &b {
            assert!(!n.contains(&a), "tick {k}: {b} still uses {a}");
        }
        if who == &a || who == &b {
            assert_eq!(n.len(), 1, "tick {k}: {who} picks one other neighbour: {n:?}");
        }
    }
    let events = std::fs::read_to_string(g.out.join("events.jsonl")).unwrap();
    assert!(events.lines().any(|l| l.contains("\"link_down\"") && l.contains("\"applied\":true")), "{events}");
}

#[test]
fn thirty_percent_loss_on_every_link_completes_formation_and_fusion() {
    let dir = tmpdir("loss");
    let loss = "\n[[faults]]\nat_tick = 0\nkind = \"loss\"\np = 0.3\n";
    let sc = with_faults("formation-circle.toml", &dir, &[], loss);
    let f = run(&sc, &dir.join("formation"), T);
    f.assert_ok();
    let s = f.summary();
    assert!([EndReason::Arrived, EndReason::MaxTicks].contains(&s.end_reason), "{s:?}");
    assert!(s.ticks > 0);
    eprintln!("30% loss: t_f {:?} s, min pair {:?} m", s.t_f_s, s.min_pairwise_distance_m);
    let sc = with_faults("fusion-consensus.toml", &dir, &[], loss);
    let f = run(&sc, &dir.join("fusion"), T);
    f.assert_ok();
    let s = f.summary();
    let e = s.figure("fusion_error").expect("a fusion error");
    assert!(e.is_finite(), "{s:?}");
}

#[test]
fn a_flood_of_bad_messages_crashes_nothing_and_changes_no_row() {
    let dir = tmpdir("flood");
    let sc = variant("formation-circle.toml", &dir, &[("max_ticks", "600"), ("formation.stop_on_arrival", "false")]);
    let clean = run(&sc, &dir.join("clean"), T);
    clean.assert_ok();
    let out = dir.join("flooded");
    let mut child = start(&sc, &out);
    let (run_id, endpoint) = run_id_and_endpoint(&first_line(&mut child));
    wait_rows(&out, 9 * 5, Duration::from_secs(30));
    let mut flood = Command::new(bin())
        .args(["flood", "--run", &run_id, "--connect", &endpoint, "--seconds", "60"])
        .args(["--zenoh-config", &creds(&out, "uav-5")])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let f = wait(child, &out, T);
    let _ = flood.kill();
    let fo = flood.wait_with_output().unwrap();
    f.assert_ok();
    let s = f.summary();
    assert!(s.decode_errors > 0, "the flood reached the run: {s:?} / {}", String::from_utf8_lossy(&fo.stderr));
    let events = std::fs::read_to_string(out.join("events.jsonl")).unwrap();
    for kind in ["malformed", "version", "stale"] {
        assert!(
            events.lines().any(|l| l.contains("decode_errors") && !l.contains(&format!("\"{kind}\":0"))),
            "no {kind} messages counted: {events}"
        );
    }
    assert!(s.deaths.is_empty(), "nothing crashed: {s:?}");
    let a = std::fs::read(clean.out.join("ticks.csv")).unwrap();
    let b = std::fs::read(out.join("ticks.csv")).unwrap();
    assert!(a == b, "the flood changed ticks.csv");
}

#[test]
fn inject_kills_a_uav_of_a_realtime_run_from_another_process() {
    let dir = tmpdir("inject");
    let sc = variant("formation-circle.toml", &dir, &[("clock", "\"realtime\""), ("speed", "4.0")]);
    let out = dir.join("out");
    let mut child = start(&sc, &out);
    let (run_id, endpoint) = run_id_and_endpoint(&first_line(&mut child));
    wait_rows(&out, 9 * 8, Duration::from_secs(30));
    let inject = creds(&out, "inject");
    let decswarm = |args: &[&str]| {
        let mut v = args.to_vec();
        v.extend(["--zenoh-config", inject.as_str()]);
        decswarm(&v)
    };
    let (code, stdout, stderr) = decswarm(&["inject", "kill", "uav-4", "--run", &run_id, "--connect", &endpoint]);
    assert_eq!(code, 0, "{stderr}");
    assert!(stdout.contains("kill applied"), "{stdout}");
    // Wrong target and a run that does not exist: exit 2, one line saying so.
    let (code, _, stderr) = decswarm(&["inject", "kill", "uav-40", "--run", &run_id, "--connect", &endpoint]);
    assert_eq!(code, 2);
    assert!(stderr.contains("uav-40"), "{stderr}");
    let (code, _, stderr) = decswarm(&["inject", "kill", "uav-1", "--run", "no-such-run", "--connect", &endpoint]);
    assert_eq!(code, 2);
    assert!(stderr.contains("no run `no-such-run`"), "{stderr}");
    // A delay no Duration holds, and a malformed name: refused, exit 2, and no UAV panics.
    let (code, _, stderr) =
        decswarm(&["inject", "delay", "uav-1", "uav-2", "--ms", "1e23", "--run", &run_id, "--connect", &endpoint]);
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains("60000"), "{stderr}");
    let (code, _, stderr) = decswarm(&["inject", "kill", "uav-01", "--run", &run_id, "--connect", &endpoint]);
    assert_eq!(code, 2);
    assert!(stderr.contains("uav-01"), "{stderr}");
    // Refused by the fault's own form before anything is sent: the run sees none of these.
    for (args, says) in [
        (&["explode", "uav-1"][..], "link_down"),
        (&["kill"][..], "needs one agent"),
        (&["link_down", "uav-1"][..], "takes no single agent"),
        (&["kill", "uav-1", "--p", "0.5"][..], "takes no --p"),
        (&["loss"][..], "--p"),
        (&["delay", "uav-1", "uav-2"][..], "--ms"),
        (&["loss", "--p", "nan"][..], "--p must be a finite number, not NaN"),
        (&["burst", "--burst-ticks", "inf"][..], "--burst-ticks must be a finite number, not inf"),
    ] {
        let mut v = vec!["inject"];
        v.extend(args);
        v.extend(["--run", &run_id, "--connect", &endpoint]);
        let (code, _, stderr) = decswarm(&v);
        assert_eq!(code, 2, "{args:?}: {stderr}");
        assert!(stderr.contains(says) && stderr.trim_end().lines().count() == 1, "{args:?}: {stderr}");
    }
    let f = wait(child, &out, T);
    f.assert_ok();
    let s = f.summary();
    let deaths = &s.deaths;
    assert_eq!(deaths.len(), 1, "{s:?}");
    assert_eq!(deaths[0].id.to_string(), "uav-4");
    let latency = deaths[0].detection_latency_s.expect("a detection latency");
    assert!(latency < 0.125, "detected within one realtime tick: {latency} s");
    let events = std::fs::read_to_string(out.join("events.jsonl")).unwrap();
    assert!(events.lines().any(|l| l.contains("\"source\":\"inject\"") && l.contains("uav-4")), "{events}");
}

#[test]
fn two_runs_at_once_are_unaffected_by_each_others_faults() {
    let dir = tmpdir("twofaults");
    let clean = variant("formation-circle.toml", &dir, &[("max_ticks", "150")]);
    let faults = "\n[[faults]]\nat_tick = 5\nkind = \"loss\"\np = 0.3\n\n[[faults]]\nat_tick = 10\nkind = \"kill\"\ntarget = \"uav-1\"\n\n[[faults]]\nat_tick = 12\nkind = \"link_down\"\nlink = [\"uav-2\", \"uav-3\"]\n";
    let broken = with_faults("formation-circle.toml", &dir, &[("max_ticks", "150"), ("seed", "1")], faults);
    let solo = run(&clean, &dir.join("solo"), T);
    solo.assert_ok();
    let a = start(&broken, &dir.join("broken"));
    let b = start(&clean, &dir.join("clean"));
    let fa = wait(a, &dir.join("broken"), T);
    let fb = wait(b, &dir.join("clean"), T);
    fa.assert_ok();
    fb.assert_ok();
    assert_eq!(fa.summary().deaths.len(), 1);
    assert!(fb.summary().deaths.is_empty());
    let x = std::fs::read(solo.out.join("ticks.csv")).unwrap();
    let y = std::fs::read(fb.out.join("ticks.csv")).unwrap();
    assert!(x == y, "the clean run next to a broken one differs from the clean run alone");
}

#[test]
fn killing_three_of_nine_is_detected_in_the_tick_and_the_survivors_arrive() {
    let dir = tmpdir("kill3");
    let faults: String = [1, 4, 7]
        .iter()
        .map(|i| format!("\n[[faults]]\nat_tick = 20\nkind = \"kill\"\ntarget = \"uav-{i}\"\n"))
        .collect();
    let sc = with_faults("formation-circle.toml", &dir, &[("assignment", "\"optimal\"")], &faults);
    let f = run(&sc, &dir.join("out"), T);
    f.assert_ok();
    let s = f.summary();
    let deaths = &s.deaths;
    assert_eq!(deaths.len(), 3, "{s:?}");
    for d in deaths {
        assert!(d.tick <= 21, "detected within one tick: {d:?}");
    }
    assert!(s.t_f_s.is_some(), "the six survivors reach the formation: {s:?}");
    let last_tick = s.ticks - 1;
    let csv = std::fs::read_to_string(f.out.join("ticks.csv")).unwrap();
    let survivors = csv.lines().filter(|l| l.starts_with(&format!("{last_tick},"))).count();
    assert_eq!(survivors, 6);
    let events = std::fs::read_to_string(f.out.join("events.jsonl")).unwrap();
    assert_eq!(events.lines().filter(|l| l.contains("\"fault\"")).count(), 3);
}

/// A scenario kill at tick k decides tick k alike in every repetition. The world used to
/// count the killed UAV dead only once its own liveliness subscriber saw the token end,
/// which can come after the orchestrator's `FaultsApplied`: the tick's neighbour lists then
/// still held the dead UAV, and its neighbours planned alone instead of with the next
/// nearest (robustness-kills, seed 3, uav-6 at tick 20: one run in five). Four repetitions
/// of that run must give the same ticks.csv: with the world's old rule, 3 of 8 runs of
/// this test failed; with the fix, 0 of 8.
#[test]
fn a_kill_decides_its_tick_alike_in_every_repetition() {
    let dir = tmpdir("killrep");
    let faults = "\n[[faults]]\nat_tick = 20\nkind = \"kill\"\ntarget = \"uav-0\"\n";
    let sc = with_faults("formation-circle.toml", &dir, &[("seed", "3")], faults);
    let mut first: Option<Vec<u8>> = None;
    for rep in 0..4 {
        let f = run(&sc, &dir.join(format!("out{rep}")), T);
        f.assert_ok();
        assert_eq!(f.summary().deaths.len(), 1);
        let ticks = std::fs::read(f.out.join("ticks.csv")).unwrap();
        match &first {
            None => first = Some(ticks),
            Some(x) => assert!(*x == ticks, "repetition {rep} differs from the first"),
        }
    }
}

#[test]
fn pause_then_resume_counts_deadline_misses_and_completes() {
    let dir = tmpdir("pause");
    let faults = "\n[[faults]]\nat_tick = 10\nkind = \"pause\"\ntarget = \"uav-2\"\n\n[[faults]]\nat_tick = 30\nkind = \"resume\"\ntarget = \"uav-2\"\n";
    let sc = with_faults("formation-circle.toml", &dir, &[("step_deadline_ms", "100.0"), ("max_ticks", "150")], faults);
    let f = run(&sc, &dir.join("out"), T);
    f.assert_ok();
    let s = f.summary();
    let misses = s.deadline_misses;
    assert!(misses >= 19, "a paused UAV misses its deadline every paused tick: {misses}");
    assert!(s.deaths.is_empty(), "a paused agent is not dead");
    assert!(s.ticks > 30, "{s:?}");
}

/// A tracking run with uav-4 joining by hand after `decswarm flood --steer` (holding
/// `flood_creds`, or none) is listening, so that the forger sees every tick.
/// `decswarm flood` against a run, started and flooding.
fn start_flood(run_id: &str, endpoint: &str, flags: &[&str], creds: &[String]) -> std::process::Child {
    let mut flood = Command::new(bin())
        .args(["flood", "--run", run_id, "--connect", endpoint])
        .args(flags)
        .args(creds)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let said = first_line(&mut flood);
    assert!(said.starts_with("flooding run"), "{said}");
    flood
}

fn steered_run(sc: &std::path::Path, out: &std::path::Path, flags: &[&str], flood_creds: Option<&str>) -> Finished {
    let mut flags = flags.to_vec();
    flags.extend(["--remote", "uav:4"]);
    let mut child = start_with(sc, out, &flags);
    let (run_id, endpoint) = run_id_and_endpoint(&first_line(&mut child));
    let creds_flags = flood_creds.map(|c| vec!["--zenoh-config".to_string(), creds(out, c)]).unwrap_or_default();
    let mut flood = start_flood(&run_id, &endpoint, &["--steer", "--seconds", "60", "--rate", "200"], &creds_flags);
    let mut uav4 = Command::new(bin())
        .args(["agent", "uav", "--id", "4", "--run", &run_id, "--connect", &endpoint])
        .args(if flags.contains(&"--open") { vec![] } else { vec!["--zenoh-config".to_string(), creds(out, "uav-4")] })
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let f = wait(child, out, T);
    let _ = flood.kill();
    let _ = flood.wait();
    let _ = uav4.kill();
    let _ = uav4.wait();
    f
}

#[test]
fn an_insider_cannot_stop_end_or_steer_a_closed_run_and_its_forgeries_change_no_row() {
    let dir = tmpdir("steer");
    let sc = variant("tracking-single.toml", &dir, &[("max_ticks", "60")]);
    let clean = run(&sc, &dir.join("clean"), T);
    clean.assert_ok();
    // The forger holds uav-4's own credentials: it stops the run on `ctl`, ends it with a
    // Done on the world's key, forges the other UAVs' controls and states and phantom
    // tokens (all dropped at the router by the run's rules), and sends NaN and wrong-size
    // messages on uav-4's own keys (dropped and counted by the receivers).
    let f = steered_run(&sc, &dir.join("forged"), &[], Some("uav-4"));
    f.assert_ok();
    let s = f.summary();
    assert!(s.decode_errors > 0, "the forgeries on its own keys reached the run: {s:?}");
    assert!(s.deaths.is_empty(), "no phantom death, nothing crashed: {s:?}");
    assert_eq!((s.end_reason, s.ticks), (EndReason::MaxTicks, 60), "neither the stop nor the Done got through");
    let a = std::fs::read_to_string(clean.out.join("ticks.csv")).unwrap();
    let b = std::fs::read_to_string(f.out.join("ticks.csv")).unwrap();
    assert!(!b.to_lowercase().contains("nan"), "a NaN reached the truth");
    assert!(a == b, "the forgeries changed ticks.csv");
    // The same forger against an --open run, with no credentials at all: it stops the run.
    // (It stops before tick 0, and the run fails to start; or it ends early.)
    let f = steered_run(&sc, &dir.join("open"), &["--open"], None);
    let stopped = f.code != 0 || {
        let s = f.summary();
        s.end_reason != EndReason::MaxTicks || s.ticks < 60
    };
    assert!(stopped, "an open run is at the mercy of any client: {} {}", f.code, f.stderr);
}

#[test]
fn a_write_error_mid_run_stops_the_swarm_reaps_every_child_and_names_the_file() {
    use std::os::unix::process::CommandExt;
    let dir = tmpdir("diskfull");
    let sc = variant("fusion-consensus.toml", &dir, &[("max_ticks", "100")]);
    let out = dir.join("out");
    let run_id = format!("diskfull{}", std::process::id());
    // The kernel refuses every write past 256 KB of one file (RLIMIT_FSIZE, its signal
    // ignored, so a write fails with EFBIG): fusion.jsonl, about 10 KB a tick, passes that
    // mid-run with every child running; the access files (50 KB) and summary.json stay
    // below it.
    let mut cmd = Command::new(bin());
    cmd.args(["run", sc.to_str().unwrap(), "--out", out.to_str().unwrap(), "--run-id", &run_id])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    // SAFETY: setrlimit and signal are async-signal-safe; the closure touches nothing else.
    unsafe {
        cmd.pre_exec(|| {
            let lim = libc::rlimit { rlim_cur: 256 << 10, rlim_max: 256 << 10 };
            if libc::setrlimit(libc::RLIMIT_FSIZE, &lim) != 0
                || libc::signal(libc::SIGXFSZ, libc::SIG_IGN) == libc::SIG_ERR
            {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    let f = wait(cmd.spawn().unwrap(), &out, T);
    assert_eq!(f.code, 1, "{}", f.stderr);
    assert!(
        f.stderr.contains("out/fusion.jsonl") && f.stderr.contains("File too large"),
        "names the file: {}",
        f.stderr
    );
    let s = f.summary();
    assert_eq!((s.end_reason, s.interrupted), (EndReason::Failed, true), "{s:?}");
    assert!(processes_with(&run_id).is_empty(), "every child reaped");
}

#[test]
fn a_panic_in_a_receive_callback_is_a_death_not_a_deaf_process() {
    let dir = tmpdir("panic");
    let sc = variant("formation-circle.toml", &dir, &[("max_ticks", "40")]);
    let out = dir.join("out");
    // uav-3 panics inside its zenoh navigation callback at tick 10 (see agents/src/uav.rs).
    let child = Command::new(bin())
        .args(["run", sc.to_str().unwrap(), "--out", out.to_str().unwrap()])
        .env("DECSWARM_PANIC", "uav-3@10")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let f = wait(child, &out, T);
    f.assert_ok();
    let s = f.summary();
    let dead: Vec<String> = s.deaths.iter().map(|d| format!("{}@{}", d.id, d.tick)).collect();
    assert_eq!(dead, ["uav-3@10"], "the panic is seen as a death in its tick: {s:?}");
    assert_eq!(s.ticks, 40, "the survivors fly on: {s:?}");
    assert!(s.deadline_misses <= 1, "no deaf process for the world to wait on: {s:?}");
    let log = std::fs::read_to_string(out.join("logs").join("uav-3.log")).unwrap();
    assert!(log.contains("a panic on purpose"), "{log}");
}

#[test]
fn an_insider_s_big_blocking_puts_stall_nothing() {
    // uav-4's own credentials, its own state key, congestion control Block: 128 KB, 1 MB
    // and 16 MB, each every 300 ms, for the whole run. The router's guard makes each put
    // droppable and drops it at the key's cap, so every tick is flown and nobody dies.
    let dir = tmpdir("bigput");
    let edits =
        [("max_ticks", "120"), ("formation.stop_on_arrival", "false"), ("clock", "\"realtime\""), ("speed", "4.0")];
    let sc = variant("formation-circle.toml", &dir, &edits);
    let out = dir.join("out");
    let mut child = start(&sc, &out);
    let (run_id, endpoint) = run_id_and_endpoint(&first_line(&mut child));
    let big =
        ["--seconds", "120", "--rate", "5", "--uav", "4", "--big", "131072", "--big", "1048576", "--big", "16777216"];
    let mut flood = start_flood(&run_id, &endpoint, &big, &["--zenoh-config".to_string(), creds(&out, "uav-4")]);
    let f = wait(child, &out, T);
    let _ = flood.kill();
    let _ = flood.wait();
    f.assert_ok();
    let s = f.summary();
    assert_eq!(s.ticks, 120, "{s:?}");
    assert_eq!(s.end_reason, EndReason::MaxTicks, "{s:?}");
    assert!(s.deaths.is_empty(), "nobody died: {s:?}");
}
