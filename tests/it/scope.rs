//! The neighbour-scoped state exchange against the all-to-all one, as real processes over a
//! real Zenoh router: the same trajectories, byte for byte, where every neighbour a UAV uses
//! stays within the scoped range; no wait on a subscription declared late; and fewer
//! deliveries.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Duration;

use crate::common::*;
use decswarm_core::UavState;
use decswarm_mission::scenario::{Scenario, StateScope};
use decswarm_mission::scope::Scope;

const T: Duration = Duration::from_secs(120);

/// 30 UAVs cross a 240 m box onto a circle of r = 200 m: their nearest neighbours stay well
/// within the 151-m reach (42 m apart on the circle), while the watch lists change as they
/// fly through each other.
const SWARM: &[&str] = &[
    "--set",
    "uav.count=30",
    "--set",
    "uav.start={ center = [0.0, 0.0], size = [240.0, 240.0], min_separation = 15.0 }",
    "--set",
    "formation.radius=200.0",
];

fn run_with(dir: &Path, tag: &str, extra: &[&str]) -> (Finished, String) {
    let out = dir.join(tag);
    let mut flags: Vec<&str> = SWARM.to_vec();
    flags.extend_from_slice(extra);
    let f = wait(start_with(&launch("formation-circle.toml"), &out, &flags), &out, T);
    assert_eq!(f.code, 0, "{tag}: {}", f.stderr);
    let ticks = std::fs::read_to_string(out.join("ticks.csv")).unwrap();
    (f, ticks)
}

/// Each tick's states from ticks.csv (those at the start of the tick, as the navigation gave
/// them, to the printed digit).
fn states(ticks: &str) -> BTreeMap<u64, Vec<Option<UavState>>> {
    let mut at: BTreeMap<u64, Vec<Option<UavState>>> = BTreeMap::new();
    for line in ticks.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let (k, id) = (f[0].parse().unwrap(), f[2].trim_start_matches("uav-").parse::<usize>().unwrap());
        let v = at.entry(k).or_insert_with(|| vec![None; 30]);
        let num = |i: usize| f[i].parse::<f64>().unwrap();
        v[id] = Some(UavState { z: 0.0, x: num(3), y: num(4), v: num(5), heading: num(6) });
    }
    at
}

#[test]
fn scoped_and_all_to_all_fly_the_same_trajectories() {
    let dir = tmpdir("scope");
    for (label, safety) in [("plain", "safety.min_separation=0.0"), ("safety", "safety.min_separation=5.0")] {
        let (near, near_ticks) = run_with(&dir, &format!("{label}-near"), &["--set", safety]);
        let (all, all_ticks) =
            run_with(&dir, &format!("{label}-all"), &["--set", safety, "--set", "net.state_scope=\"all\""]);
        let (sn, sa) = (near.summary(), all.summary());
        assert!(sn.t_f_s.is_some(), "{label}: the swarm arrives");
        assert_eq!(sn.late_subscriptions, 0, "{label}: a wait ran out on a late subscription");
        assert_eq!(sa.late_subscriptions, 0);
        assert_eq!(sn.decode_errors, 0, "{label}: {:?}", sn.decode_errors_by_process);
        // The same neighbours, controls and states at every tick, to the printed digit.
        assert!(near_ticks == all_ticks, "{label}: scoped and all-to-all runs differ");
        assert_eq!(sn.safety_interventions, sa.safety_interventions);
        if label == "safety" {
            assert!(sn.safety_interventions > 0, "the layer acted, so its scoped view was used");
        }

        // The scoped run did scope, and re-subscribed as the UAVs moved: recompute each
        // tick's lists from the positions, with the run's own scope.
        let sc = Scenario::from_toml_str(&std::fs::read_to_string(near.out.join("scenario.toml")).unwrap()).unwrap();
        let flight = sc.flight().unwrap();
        assert_eq!(flight.net().state_scope, StateScope::Near);
        let scope = Scope::of(&flight).unwrap();
        let (mut watched, mut entered, mut used_beyond) = (0usize, 0usize, 0usize);
        let mut prev: Option<Vec<Vec<u32>>> = None;
        let at = states(&near_ticks);
        for (k, pos) in &at {
            let lists = scope.lists(*k, pos, &|_, _, _| true);
            watched += lists.iter().map(|l| l.watch.len()).sum::<usize>();
            if let Some(p) = &prev {
                entered +=
                    lists.iter().zip(p).map(|(l, p)| l.watch.iter().filter(|j| !p.contains(j)).count()).sum::<usize>();
            }
            prev = Some(lists.iter().map(|l| l.watch.clone()).collect());
            // Every neighbour a UAV used is on its near list.
            for line in near_ticks.lines().skip(1).filter(|l| l.starts_with(&format!("{k},"))) {
                let f: Vec<&str> = line.split(',').collect();
                let id: usize = f[2].trim_start_matches("uav-").parse().unwrap();
                for n in f[11].split(';').filter(|s| !s.is_empty()) {
                    used_beyond += usize::from(!lists[id].near.contains(&n.parse().unwrap()));
                }
            }
        }
        let mean_watch = watched as f64 / (at.len() * 30) as f64;
        eprintln!("{label}: {mean_watch:.1} UAVs watched on average, {entered} entries into a watch list");
        // The safety layer's interaction radius (106 m) covers much of the box.
        let most = if label == "plain" { 12.0 } else { 22.0 };
        assert!(mean_watch < most, "{label}: {mean_watch:.1} UAVs watched on average, of 29");
        assert!(entered > 50, "{label}: only {entered} UAVs entered a watch list after the start");
        assert_eq!(used_beyond, 0, "{label}: a neighbour used from beyond the near list");
    }
}

/// `net.uavs_per_process`: 30 UAVs flown 7 a process (blocks 0–6, …, 21–27 and 28–29), each
/// still its own agent, fly byte for byte what 30 processes fly. A kill of uav-9 takes its
/// process, UAVs 7–13, at the tick of the fault, and the run goes on exactly as one in which
/// those seven were killed one by one: the same deaths and ticks.csv. Nothing is left.
#[test]
fn uavs_flown_several_a_process_fly_the_same_trajectories_and_die_with_their_process() {
    let dir = tmpdir("hosted");
    let plain = ["--set", "safety.min_separation=0.0"];
    let hosted = [plain.as_slice(), &["--set", "net.uavs_per_process=7"]].concat();
    let (one, one_ticks) = run_with(&dir, "one", &plain);
    let (seven, seven_ticks) = run_with(&dir, "seven", &hosted);
    assert!(one.summary().t_f_s.is_some(), "the swarm arrives");
    assert!(one_ticks == seven_ticks, "30 processes and 5 fly different trajectories");
    let mut logs: Vec<String> = std::fs::read_dir(seven.out.join("logs"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|f| f.starts_with("uav"))
        .collect();
    logs.sort();
    assert_eq!(logs, ["uavs-0-6.log", "uavs-14-20.log", "uavs-21-27.log", "uavs-28-29.log", "uavs-7-13.log"]);
    let s = seven.summary();
    assert_eq!((s.late_subscriptions, s.decode_errors), (0, 0), "{:?}", s.decode_errors_by_process);

    let kill = |t: &str| format!("{{ at_tick = 10, kind = \"kill\", target = \"{t}\" }}");
    let one_by_one: Vec<String> = (7..14).map(|i| kill(&format!("uav-{i}"))).collect();
    let faults = format!("faults=[{}]", one_by_one.join(", "));
    let (killed, killed_ticks) = run_with(&dir, "killed", &[plain.as_slice(), &["--set", &faults]].concat());
    let faults = format!("faults=[{}]", kill("uav-9"));
    let (host_killed, host_ticks) = run_with(&dir, "host-killed", &[hosted.as_slice(), &["--set", &faults]].concat());
    let deaths = |f: &Finished| {
        let mut d: Vec<(String, u64)> = f.summary().deaths.iter().map(|d| (d.id.to_string(), d.tick)).collect();
        d.sort();
        d
    };
    let mut expected: Vec<(String, u64)> = (7..14).map(|i| (format!("uav-{i}"), 10)).collect();
    expected.sort();
    assert_eq!(deaths(&host_killed), expected, "the kill took uav-9's process");
    assert_eq!(deaths(&killed), expected);
    assert!(killed_ticks == host_ticks, "a process's death is its UAVs' deaths, tick for tick");
    assert!(!host_ticks.lines().any(|l| l.split(',').nth(2) == Some("uav-9") && l.starts_with("11,")));
    for out in [&seven.out, &host_killed.out] {
        let needle = out.to_string_lossy().into_owned();
        assert!(processes_with(&needle).is_empty(), "processes left for {needle}");
    }
}
