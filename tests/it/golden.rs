//! Golden outputs: every launch file, cut to a short run, gives the same bytes as when the
//! hashes below were taken. A change of output that is meant has to change this table, in
//! the commit that means it.
//!
//! Pinned per launch file: sha256 of `ticks.csv`, of `fusion.jsonl` (fusion runs) or
//! `tracking.jsonl` (tracking runs), of
//! `metrics.csv` without its timing columns (`t_c_ms_mean`, `t_c_ms_max`, `t_c_cpu_ms_mean`,
//! `t_c_cpu_ms_max`, the last four),
//! and of the non-wall-clock keys of `summary.json` (the keys of [`REPRODUCIBLE`], as
//! compact JSON in that order). `DECSWARM_GOLDEN_PRINT=1` prints the table for the current
//! code instead of checking it.

use std::path::Path;
use std::time::Duration;

use crate::common::*;
use sha2::{Digest, Sha256};

/// The short run: long enough that every fusion phase and the first formation moves show.
const TICKS: &str = "40";

/// summary.json keys that do not depend on wall-clock time.
const REPRODUCIBLE: &[&str] = &[
    "name",
    "mission",
    "control",
    "clock",
    "seed",
    "n_uavs",
    "n_sensors",
    "ticks",
    "end_reason",
    "interrupted",
    "t_f_s",
    "min_pairwise_distance_m",
    "min_pairwise_distance_sampled_m",
    "mean_pairwise_distance_m",
    "t_f_lower_bound_s",
    "target_max_range_m",
    "tracking_error_m",
    "fusion_error",
    "fusion_pos_rmse_m",
    "nees",
    "fusion_ticks",
    "deaths",
    "deadline_misses",
    "safety_interventions",
    "decode_errors",
    "decode_errors_by_process",
];

/// (launch file, ticks.csv, fusion.jsonl or tracking.jsonl or "-", metrics.csv prefix,
/// summary keys), 16 hex
/// digits of each sha256.
const GOLDEN: &[(&str, &str, &str, &str, &str)] = &[
    ("formation-circle-central.toml", "f2967fed2369dad6", "-", "cd37b5e6ad71396d", "e99e138a68693fbc"),
    ("formation-circle.toml", "afbf7dcf3d83dc52", "-", "9a03eb0d385052ef", "5d5545538811c3f1"),
    ("formation-grid.toml", "7d2f0a55733927f1", "-", "3ae25499359c20d1", "36943a063a88adfe"),
    ("formation-links.toml", "7691b1141c98ac81", "-", "7e057c3f911754ae", "0cd871d4c0e96c94"),
    ("formation-obstacles.toml", "ea2a3c9b24f67bb1", "-", "1759ab65748dfe16", "02481b1571464da0"),
    ("formation-rectangle-central.toml", "83d5b4203b2c5bcf", "-", "8b0c5bced6d110e6", "00848cbdd21f1253"),
    ("formation-rectangle.toml", "25bbfff8f0e1c2a8", "-", "499865abbde867b3", "b240ffa3d8e291c9"),
    ("formation-sphere.toml", "cf97598a1de3ef4d", "-", "866e7de4127fde74", "d6970535b089859e"),
    ("formation-square-central.toml", "7a82dc6e67334512", "-", "ac7bc6785a2fdf23", "f1ccdf51f0cd85d3"),
    ("formation-square.toml", "d74fc9e0498f9ce0", "-", "fb6cd682d71ce4e3", "f8112bb7678c8c4a"),
    ("formation-wind.toml", "e279037bd713ce3b", "-", "75020432bed6a940", "e6b170ff2ab5a8f1"),
    ("fusion-bayesian.toml", "993bbd10b70dafb0", "2fce4e9ac31b1e10", "0f9cd3a102724645", "c98fed029850b51a"),
    ("fusion-consensus.toml", "71fc4334b58b6680", "9c8d1a93bdecdfc3", "3b2c124ae861c541", "b1ed1c9f3d59b4c7"),
    ("fusion-switching.toml", "a8acda72060aff66", "bffa392483c84c93", "799d1f33c451bb60", "ab0bb9975e9c1182"),
    ("tracking-multi-central.toml", "f00ad43d8543d1b1", "8d87b89e59ff5925", "0bf3d380e42ded89", "fd29682e7aa9bf1c"),
    ("tracking-multi.toml", "22034bbae1708d3a", "b525712b976518fc", "96e144c94020fb35", "cb339a06a05115dd"),
    ("tracking-single-central.toml", "ae68e51cd481f5cc", "b77d05269f218de7", "d479543b98a763bb", "0d7a114913c6073a"),
    ("tracking-single.toml", "eee5d6cea04c46c6", "086f6741217324b3", "ace9a9776fc845dd", "c85931d0441ddcb1"),
];

fn sha(bytes: &[u8]) -> String {
    let d = Sha256::digest(bytes);
    d.iter().take(8).map(|b| format!("{b:02x}")).collect()
}

fn hashes(out: &Path) -> (String, String, String, String) {
    let read = |f: &str| std::fs::read(out.join(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
    let ticks = sha(&read("ticks.csv"));
    let jsonl = ["fusion.jsonl", "tracking.jsonl"].into_iter().find(|f| out.join(f).exists());
    let fusion = jsonl.map_or("-".into(), |f| sha(&read(f)));
    let metrics = String::from_utf8(read("metrics.csv")).unwrap();
    let cut: String = metrics
        .lines()
        .map(|l| {
            let cells: Vec<&str> = l.split(',').collect();
            cells[..cells.len() - 4].join(",") + "\n"
        })
        .collect();
    let s: serde_json::Value = serde_json::from_slice(&read("summary.json")).unwrap();
    let keys: Vec<String> = REPRODUCIBLE
        .iter()
        .map(|k| format!("{}:{}", serde_json::to_string(k).unwrap(), s.get(*k).unwrap_or(&serde_json::Value::Null)))
        .collect();
    (ticks, fusion, sha(cut.as_bytes()), sha(keys.join(",").as_bytes()))
}

#[test]
fn every_launch_file_gives_its_golden_outputs() {
    let dir = tmpdir("golden");
    let mut files: Vec<String> = std::fs::read_dir(Path::new(env!("CARGO_MANIFEST_DIR")).join("launch"))
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".toml"))
        .collect();
    files.sort();
    let print = std::env::var_os("DECSWARM_GOLDEN_PRINT").is_some();
    let mut table = String::new();
    let mut wrong = vec![];
    for f in &files {
        let sc = variant(f, &dir, &[("max_ticks", TICKS)]);
        let out = dir.join(f.trim_end_matches(".toml"));
        let r = run(&sc, &out, Duration::from_secs(120));
        assert_eq!(r.code, 0, "{f}: {}", r.stderr);
        let (t, fu, m, s) = hashes(&out);
        table += &format!("    (\"{f}\", \"{t}\", \"{fu}\", \"{m}\", \"{s}\"),\n");
        match GOLDEN.iter().find(|g| g.0 == f) {
            Some(g) if (g.1, g.2, g.3, g.4) == (t.as_str(), fu.as_str(), m.as_str(), s.as_str()) => {}
            Some(g) => wrong.push(format!("{f}: want {g:?}, got ({t}, {fu}, {m}, {s}); outputs in {}", out.display())),
            None => wrong.push(format!("{f}: no golden entry")),
        }
    }
    if print {
        println!("const GOLDEN: &[(&str, &str, &str, &str, &str)] = &[\n{table}];");
        return;
    }
    assert!(wrong.is_empty(), "golden outputs differ:\n{}\nthe current table:\n{table}", wrong.join("\n"));
    assert_eq!(GOLDEN.len(), files.len(), "a golden entry for every launch file and no more");
}
