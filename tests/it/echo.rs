//! `decswarm echo`, the tick protocol alone, on real processes: it runs with both ways of
//! taking messages, prints its figure, leaves no process behind, and refuses bad input.

use std::time::{Duration, Instant};

use crate::common::*;

#[test]
fn the_protocol_alone_runs_both_ways_and_cleans_up() {
    for delivery in ["callback", "channel"] {
        let (code, out, err) = decswarm(&["echo", "--uavs", "4", "--ticks", "60", "--delivery", delivery]);
        assert_eq!(code, 0, "{err}");
        let line = out.lines().find(|l| l.starts_with("echo: 4 UAVs, 50 ticks")).unwrap_or_else(|| panic!("{out}"));
        let rate: f64 = line.split(": ").last().unwrap().split_whitespace().next().unwrap().parse().unwrap();
        assert!(rate > 0.0 && line.contains(&format!("delivery {delivery}")), "{line}");
    }
    let start = Instant::now();
    while !processes_with("echo-node").is_empty() {
        assert!(start.elapsed() < Duration::from_secs(3), "echo processes left: {:?}", processes_with("echo-node"));
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// The scoped floor: each of 6 UAVs waits for the states of only its 2 ring neighbours (a
/// UAV that counted to N − 1 would never send its control, and the world would time out).
#[test]
fn the_scoped_protocol_runs_with_states_of_k_neighbours_only() {
    let (code, out, err) = decswarm(&["echo", "--uavs", "6", "--ticks", "60", "--scope", "2"]);
    assert_eq!(code, 0, "{err}");
    assert!(out.lines().any(|l| l.starts_with("echo: 6 UAVs, 50 ticks, states 2 each")), "{out}");
}

/// Several UAVs a process: 7 UAVs in blocks of 3, 3 and 1, all-to-all and scoped. A UAV
/// whose states from another block, or from its own, did not arrive would never send its
/// control, and the world would time out.
#[test]
fn uavs_hosted_several_a_process_run_the_same_protocol() {
    for scope in ["0", "2"] {
        let (code, out, err) =
            decswarm(&["echo", "--uavs", "7", "--ticks", "60", "--scope", scope, "--per-process", "3"]);
        assert_eq!(code, 0, "{err}");
        assert!(
            out.lines().any(|l| l.starts_with("echo: 7 UAVs, 50 ticks") && l.contains("3 UAVs a process")),
            "{out}"
        );
    }
    let start = Instant::now();
    while !processes_with("echo-node").is_empty() {
        assert!(start.elapsed() < Duration::from_secs(3), "echo processes left: {:?}", processes_with("echo-node"));
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn bad_echo_arguments_exit_2() {
    let bad: [&[&str]; 6] = [
        &["echo", "--uavs", "1"],
        &["echo", "--ticks", "5"],
        &["echo", "--delivery", "carrier-pigeon"],
        &["echo", "--uavs", "4", "--scope", "4"],
        &["echo", "--uavs", "4", "--per-process", "0"],
        &["echo", "--uavs", "4", "--per-process", "5"],
    ];
    for args in bad {
        let (code, _, err) = decswarm(args);
        assert_eq!(code, 2, "{args:?}: {err}");
        assert!(err.contains("--"), "{err}");
    }
}

/// `decswarm scale` refuses a bad size or count before it runs anything.
#[test]
fn bad_scale_arguments_exit_2() {
    let dir = tmpdir("scale-bad");
    let out = dir.join("out");
    for args in [["--per-process", "0"], ["--reps", "0"], ["--uavs", "1"]] {
        let (code, _, err) = decswarm(&["scale", args[0], args[1], "--out", out.to_str().unwrap()]);
        assert_eq!(code, 2, "{args:?}: {err}");
        assert!(err.contains("--per-process"), "{err}");
        assert!(!out.join("scale.csv").exists(), "{args:?}: nothing ran");
    }
}
