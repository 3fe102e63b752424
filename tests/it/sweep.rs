//! `decswarm sweep` end to end: a 2 × 2 grid of real fusion runs, its results.csv, a PNG
//! and an SVG figure, the report, and resuming.

use crate::common::*;

#[test]
fn a_small_sweep_runs_plots_reports_and_resumes() {
    let dir = tmpdir("sweep");
    let base = launch("fusion-consensus.toml");
    let file = dir.join("small.toml");
    std::fs::write(
        &file,
        format!(
            r#"name = "small"
base = "{}"
seeds = 2
[set]
max_ticks = 40
[[vary]]
key = "fusion.graph.pe"
values = [0.3, 0.7]
[[plot]]
file = "small-pe"
title = "Fusion error against P_e"
x = "fusion.graph.pe"
y = "fusion_error"
x_label = "P_e"
y_label = "fusion error"
thesis = "The error falls with P_e."
check = [{{ kind = "decreasing" }}]
"#,
            base.display()
        ),
    )
    .unwrap();
    let out = dir.join("out");
    let o = out.to_str().unwrap();
    let (code, _, stderr) = decswarm(&["sweep", file.to_str().unwrap(), "--out", o, "--jobs", "2"]);
    assert_eq!(code, 0, "{stderr}");
    let text = std::fs::read_to_string(out.join("small/results.csv")).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let csv = Csv::parse(&text);
    assert_eq!(csv.rows.len(), 4, "2 values × 2 graphs: {:?}", csv.rows);
    assert!(csv.numbers("fusion_error").iter().all(|e| e.is_finite()), "{:?}", csv.rows);
    assert!(csv.rows.iter().all(|f| f[csv.col("ticks")] == "40"), "{:?}", csv.rows);
    let png = std::fs::read(out.join("figures/small-pe.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "a PNG");
    assert!(png.len() > 5_000, "a drawn PNG, not an empty one");
    let svg = std::fs::read_to_string(out.join("figures/small-pe.svg")).unwrap();
    assert!(
        svg.starts_with("<svg") && svg.contains("P_e") && svg.trim_end().ends_with("</svg>"),
        "an SVG with its axis label"
    );
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(report.contains("figures/small-pe.png") && report.contains("The error falls with P_e."), "{report}");
    let verdict = ["**agrees**", "**differs**", "**unresolved**"].iter().any(|v| report.contains(v));
    assert!(verdict && report.contains("95 % CI ["), "a verdict with its interval: {report}");

    // Resume: nothing to do the second time; one row removed is run again, alone.
    let (code, _, stderr) = decswarm(&["sweep", file.to_str().unwrap(), "--out", o]);
    assert_eq!(code, 0, "{stderr}");
    assert!(stderr.contains("4 of 4 runs are already in results.csv"), "{stderr}");
    let kept: Vec<&str> = lines[..4].to_vec();
    std::fs::write(out.join("small/results.csv"), kept.join("\n") + "\n").unwrap();
    let (code, _, stderr) = decswarm(&["sweep", file.to_str().unwrap(), "--out", o]);
    assert_eq!(code, 0, "{stderr}");
    assert!(stderr.contains("3 of 4 runs are already in results.csv; running the other 1"), "{stderr}");
    let again = std::fs::read_to_string(out.join("small/results.csv")).unwrap();
    assert_eq!(again.lines().count(), 5);
    // The same figures (all but the wall-clock column, the last).
    let strip = |l: &str| l.rsplit_once(',').unwrap().0.to_string();
    assert_eq!(strip(again.lines().last().unwrap()), strip(lines[4]), "the rerun reproduces the removed row");
}

#[test]
fn a_bad_sweep_file_exits_2_naming_the_key_and_runs_nothing() {
    let dir = tmpdir("badsweep");
    let file = dir.join("bad.toml");
    let base = launch("fusion-consensus.toml");
    std::fs::write(
        &file,
        format!(
            "name = \"bad\"\nbase = \"{}\"\n[[vary]]\nkey = \"fusion.sensor_count\"\nvalues = [3]\n",
            base.display()
        ),
    )
    .unwrap();
    let out = dir.join("out");
    let (code, _, stderr) = decswarm(&["sweep", file.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains("bad.toml") && stderr.contains("sensor_count"), "{stderr}");
    assert!(!out.join("bad/results.csv").exists());
}

#[test]
fn plot_draws_a_runs_figures_from_its_files() {
    let dir = tmpdir("plot");
    let sc = variant("tracking-multi.toml", &dir, &[("max_ticks", "30")]);
    let f = run(&sc, &dir.join("out"), std::time::Duration::from_secs(60));
    f.assert_ok();
    let (code, stdout, stderr) = decswarm(&["plot", f.out.to_str().unwrap()]);
    assert_eq!(code, 0, "{stderr}");
    for stem in ["trajectories", "pairwise", "tracking_err_m", "t_c_ms_mean"] {
        let png = std::fs::read(f.out.join("figures").join(format!("{stem}.png"))).unwrap();
        assert_eq!(&png[..4], b"\x89PNG", "{stem}");
        assert!(stdout.contains(&format!("{stem}.svg")), "{stdout}");
    }
    // The targets' truth is drawn with the UAVs.
    let svg = std::fs::read_to_string(f.out.join("figures/trajectories.svg")).unwrap();
    assert!(svg.contains("target-2") && svg.contains("uav-4"), "legend names targets and UAVs");
    let (code, _, stderr) = decswarm(&["plot", dir.to_str().unwrap()]);
    assert_eq!(code, 2, "not a run directory: {stderr}");
}
