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

    // Resume: nothing to do the second time. A row removed whose run directory is whole
    // is taken back from it; a run removed with its directory is run again, alone.
    let (code, _, stderr) = decswarm(&["sweep", file.to_str().unwrap(), "--out", o]);
    assert_eq!(code, 0, "{stderr}");
    assert!(stderr.contains("4 of 4 runs are already done"), "{stderr}");
    let kept: Vec<&str> = lines[..4].to_vec();
    let last_id = lines[4].split(',').nth(2).unwrap();
    std::fs::write(out.join("small/results.csv"), kept.join("\n") + "\n").unwrap();
    let (code, _, stderr) = decswarm(&["sweep", file.to_str().unwrap(), "--out", o]);
    assert_eq!(code, 0, "{stderr}");
    assert!(stderr.contains("4 of 4 runs are already done"), "{stderr}");
    let back = std::fs::read_to_string(out.join("small/results.csv")).unwrap();
    assert_eq!(back, text, "the row comes back from its run's directory, unchanged");
    std::fs::write(out.join("small/results.csv"), kept.join("\n") + "\n").unwrap();
    std::fs::remove_dir_all(out.join("small/runs").join(last_id)).unwrap();
    let (code, _, stderr) = decswarm(&["sweep", file.to_str().unwrap(), "--out", o]);
    assert_eq!(code, 0, "{stderr}");
    assert!(stderr.contains("3 of 4 runs are already done; running the other 1"), "{stderr}");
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

/// results.csv's columns that time the run (wall clock or CPU), which no rerun reproduces.
const TIMING: [&str; 4] = ["t_c_ms", "t_c_p99_ms", "t_c_cpu_ms", "wall_s"];

/// A results.csv's rows without the timing columns, in grid order (point, then rep).
pub fn untimed(path: &std::path::Path) -> Vec<Vec<String>> {
    let csv = Csv::read(path);
    let keep: Vec<usize> = (0..csv.header.len()).filter(|&i| !TIMING.contains(&csv.header[i].as_str())).collect();
    let mut rows: Vec<Vec<String>> = csv.rows.iter().map(|r| keep.iter().map(|&i| r[i].clone()).collect()).collect();
    rows.sort();
    rows
}

/// Runs a shell command line with these variables set; panics with its output on failure.
fn shell(line: &str, env: &[(&str, &str)]) {
    let o = std::process::Command::new("sh")
        .args(["-c", line])
        .envs(env.iter().copied())
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .stdin(std::process::Stdio::null())
        .output()
        .unwrap();
    let (out, err) = (String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert!(o.status.success(), "{line}: {}\n{out}\n{err}", o.status);
}

/// The `sh -c` arguments of each Job in docs/cluster/k8s-job.yaml, in order: the lines of
/// each folded scalar (`- >-`) under `args:`, joined by spaces as YAML folds them.
fn k8s_commands(yaml: &str) -> Vec<String> {
    let lines: Vec<&str> = yaml.lines().collect();
    let mut out = vec![];
    for (i, l) in lines.iter().enumerate() {
        if l.trim() == "- >-" && lines[i - 1].trim() == "args:" {
            let indent = l.len() - l.trim_start().len();
            let body: Vec<&str> = lines[i + 1..]
                .iter()
                .take_while(|b| b.len() - b.trim_start().len() > indent && !b.trim().is_empty())
                .map(|b| b.trim())
                .collect();
            out.push(body.join(" "));
        }
    }
    out
}

/// A sweep of 2 radii × 2 seeds of a 24-tick circle, with one figure: `dir/grid.toml`.
pub fn grid(dir: &std::path::Path) -> std::path::PathBuf {
    let file = dir.join("grid.toml");
    std::fs::write(
        &file,
        format!(
            r#"name = "grid"
base = "{}"
seeds = 2
[set]
max_ticks = 24
[[vary]]
key = "formation.radius"
values = [30.0, 45.0]
[[plot]]
file = "grid-radius"
title = "Closest pass against the radius"
x = "formation.radius"
y = "min_pairwise_distance_m"
x_label = "radius (m)"
y_label = "closest pass (m)"
"#,
            launch("formation-circle.toml").display()
        ),
    )
    .unwrap();
    file
}

/// One grid run four ways beyond one machine, each against the same grid run unsharded:
/// GNU parallel over `docs/cluster/parallel.sh`'s two shards, the Kubernetes Indexed Job's
/// two pods and its merge Job (their command lines, as this machine has no Kubernetes), and
/// `--list`'s commands run one by one (a real Slurm runs its templates in `slurm.rs`). The
/// merged results.csv equals the unsharded one in every column but the timing ones, and
/// each merge writes the report.
#[test]
fn shards_from_every_cluster_template_merge_to_the_unsharded_sweep() {
    let dir = tmpdir("cluster");
    let file = grid(&dir);
    let f = file.to_str().unwrap();
    let one = dir.join("one");
    let (code, _, stderr) = decswarm(&["sweep", f, "--out", one.to_str().unwrap(), "--jobs", "1"]);
    assert_eq!(code, 0, "{stderr}");
    let want = untimed(&one.join("grid/results.csv"));
    assert_eq!(want.len(), 4, "2 radii × 2 seeds");
    let cluster = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/cluster");
    let template = |name: &str| cluster.join(name).display().to_string();
    let merged_equals = |out: &std::path::Path, how: &str| {
        assert_eq!(untimed(&out.join("merged/grid/results.csv")), want, "{how}: merged against unsharded");
        let report = std::fs::read_to_string(out.join("merged/report.md")).unwrap();
        assert!(report.contains("figures/grid-radius.png"), "{how}: {report}");
        assert!(out.join("merged/grid/runs").read_dir().unwrap().count() >= 4, "{how}: the runs are linked in");
    };

    // GNU parallel, as CI has it from Debian's `parallel`.
    let has_parallel =
        std::process::Command::new("parallel").arg("--version").output().is_ok_and(|o| o.status.success());
    if has_parallel {
        let out = dir.join("parallel");
        let o = out.to_str().unwrap();
        shell(
            &format!("sh {}", template("parallel.sh")),
            &[("DECSWARM", bin()), ("SWEEPS", f), ("OUT", o), ("SHARDS", "2")],
        );
        merged_equals(&out, "GNU parallel");
        for k in 1..=2 {
            assert_eq!(Csv::read(&out.join(format!("shard-{k}/grid/results.csv"))).rows.len(), 2, "shard {k}/2");
        }
    } else {
        assert!(std::env::var("CI").is_err(), "GNU parallel is missing: .ci/run installs Debian's `parallel`");
        eprintln!("=== SKIPPED the GNU parallel template: no `parallel` on PATH ===");
    }

    // The Kubernetes Jobs' container commands: the shards' pods, then the merge Job.
    let yaml = std::fs::read_to_string(cluster.join("k8s-job.yaml")).unwrap();
    let commands = k8s_commands(&yaml);
    assert_eq!(commands.len(), 2, "a shard Job and a merge Job: {commands:?}");
    let out = dir.join("k8s");
    let o = out.to_str().unwrap();
    for index in ["0", "1"] {
        let env = [("DECSWARM", bin()), ("SWEEPS", f), ("OUT", o), ("SHARDS", "2"), ("JOB_COMPLETION_INDEX", index)];
        shell(&commands[0], &env);
    }
    shell(&commands[1], &[("DECSWARM", bin()), ("SWEEPS", f), ("OUT", o)]);
    merged_equals(&out, "Kubernetes");

    // `--list`: one command a line, each run alone, then the sweep takes them in.
    let out = dir.join("list");
    let o = out.to_str().unwrap();
    let (code, listed, stderr) = decswarm(&["sweep", f, "--list", "--out", o]);
    assert_eq!(code, 0, "{stderr}");
    let lines: Vec<&str> = listed.lines().collect();
    assert_eq!(lines.len(), 4, "{listed}");
    for l in &lines[..3] {
        shell(l, &[]);
    }
    let (_, relisted, _) = decswarm(&["sweep", f, "--list", "--out", o]);
    assert_eq!(relisted.lines().collect::<Vec<_>>(), [lines[3]], "only the run not done is listed again");
    shell(lines[3], &[]);
    let (code, _, stderr) = decswarm(&["sweep", f, "--out", o]);
    assert_eq!(code, 0, "{stderr}");
    assert!(stderr.contains("4 of 4 runs are already done"), "{stderr}");
    assert_eq!(untimed(&out.join("grid/results.csv")), want, "--list's runs against unsharded");

    // A merge that lacks a shard names what is missing, exits 2 and writes nothing.
    let (code, _, stderr) = decswarm(&[
        "sweep",
        f,
        "--merge",
        dir.join("k8s/shard-1").to_str().unwrap(),
        "--out",
        dir.join("partial").to_str().unwrap(),
    ]);
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains("2 of the 4 runs are in none of the merged directories"), "{stderr}");
    assert!(!dir.join("partial/grid/results.csv").exists());
}

/// A shard built to attack the merge: each is refused with exit 2, naming the file, and
/// `--out` gets nothing; the files outside the shard are neither read into `--out` nor
/// written. Then `--list` with a newline in `--out`, and `export` and `plot` on a run
/// directory with links planted in it.
#[test]
fn a_hostile_shard_is_refused_and_nothing_outside_out_is_read_or_written() {
    let dir = tmpdir("hostile");
    let file = dir.join("h.toml");
    let sweep = format!(
        "name = \"h\"\nbase = \"{}\"\nseeds = 2\n[set]\nmax_ticks = 8\n[[vary]]\nkey = \"formation.radius\"\nvalues = [30.0]\n",
        launch("formation-circle.toml").display()
    );
    std::fs::write(&file, sweep).unwrap();
    let f = file.to_str().unwrap();
    let good = dir.join("good");
    let (code, _, stderr) = decswarm(&["sweep", f, "--out", good.to_str().unwrap(), "--jobs", "1"]);
    assert_eq!(code, 0, "{stderr}");
    let results = Csv::read(&good.join("h/results.csv"));
    let c = results.col("run_id");
    let ids: Vec<String> = results.rows.iter().map(|r| r[c].clone()).collect();
    assert_eq!(ids.len(), 2);
    let secret = dir.join("secret");
    std::fs::create_dir_all(&secret).unwrap();
    std::fs::write(secret.join("passwd"), "root:x:0:0").unwrap();

    // Each shard: a copy of the good one, with one edit.
    let set_cell = |h: &std::path::Path, col: &str, to: &str| {
        let mut csv = Csv::read(&h.join("results.csv"));
        let c = csv.col(col);
        csv.rows[0][c] = to.to_string();
        let mut text = csv.header.join(",") + "\n";
        for r in &csv.rows {
            text += &(r.join(",") + "\n");
        }
        std::fs::write(h.join("results.csv"), text).unwrap();
    };
    let run0 = |h: &std::path::Path| h.join("runs").join(&ids[0]);
    type Edit<'a> = Box<dyn Fn(&std::path::Path) + 'a>;
    let attacks: Vec<(&str, Edit, &str)> = vec![
        ("absolute", Box::new(|h| set_cell(h, "run_id", secret.to_str().unwrap())), "is not the id of its point's run"),
        ("dotdot", Box::new(|h| set_cell(h, "run_id", "../../../secret")), "is not the id of its point's run"),
        ("other-run", Box::new(|h| set_cell(h, "run_id", &ids[1])), "is not the id of its point's run"),
        ("no-figures", Box::new(|h| set_cell(h, "ticks", "")), "lacks its figures"),
        ("wrong-value", Box::new(|h| set_cell(h, "formation.radius", "45")), "not its point's"),
        (
            "symlink",
            Box::new(|h| std::os::unix::fs::symlink(secret.join("passwd"), run0(h).join("x")).unwrap()),
            "a symbolic link",
        ),
        (
            "symlinked-run",
            Box::new(|h| {
                std::fs::remove_dir_all(run0(h)).unwrap();
                std::os::unix::fs::symlink(&secret, run0(h)).unwrap();
            }),
            "a symbolic link",
        ),
        (
            "fifo",
            Box::new(|h| {
                let p = run0(h).join("pipe");
                let ok = std::process::Command::new("mkfifo").arg(&p).status().unwrap().success();
                assert!(ok, "mkfifo");
            }),
            "FIFO",
        ),
        (
            "scenario",
            Box::new(|h| {
                let p = run0(h).join("scenario.toml");
                let text = std::fs::read_to_string(&p).unwrap().replace("radius = 30.0", "radius = 45.0");
                std::fs::write(p, text).unwrap();
            }),
            "is not the scenario of",
        ),
    ];
    for (name, edit, says) in attacks {
        let shard = dir.join(name);
        let ok = std::process::Command::new("cp").arg("-a").arg(&good).arg(&shard).status().unwrap().success();
        assert!(ok, "cp -a");
        edit(&shard.join("h"));
        let out = dir.join(format!("{name}-out"));
        let (code, _, stderr) =
            decswarm(&["sweep", f, "--merge", shard.to_str().unwrap(), "--out", out.to_str().unwrap()]);
        assert_eq!(code, 2, "{name}: {stderr}");
        assert!(stderr.contains(says), "{name}: {stderr}");
        assert!(stderr.contains(&shard.display().to_string()), "{name} names the file: {stderr}");
        assert!(!out.join("h/results.csv").exists(), "{name}: nothing merged");
        let linked = out.join("h/runs").read_dir().map(|d| d.count()).unwrap_or(0);
        assert_eq!(linked, 0, "{name}: no run linked in");
    }
    assert_eq!(std::fs::read_to_string(secret.join("passwd")).unwrap(), "root:x:0:0");
    assert_eq!(secret.read_dir().unwrap().count(), 1, "nothing written beside the secret");

    // `--list` with a newline in `--out`: refused, and no command printed.
    let nl = dir.join("a\nb");
    let (code, listed, stderr) = decswarm(&["sweep", f, "--list", "--out", nl.to_str().unwrap()]);
    assert_eq!(code, 2, "{stderr}");
    assert!(listed.is_empty() && stderr.contains("control character"), "{listed} / {stderr}");
    assert!(!nl.exists());

    // `export` and `plot` write through no link they did not make.
    let run = good.join("h/runs").join(&ids[0]);
    let _ = std::fs::remove_file(run.join("run.mcap"));
    std::os::unix::fs::symlink(secret.join("passwd"), run.join("run.mcap")).unwrap();
    let _ = std::fs::remove_dir_all(run.join("figures"));
    std::os::unix::fs::symlink(&secret, run.join("figures")).unwrap();
    let (code, _, stderr) = decswarm(&["export", run.to_str().unwrap()]);
    assert_ne!(code, 0, "export through a link: {stderr}");
    assert!(stderr.contains("symbolic link"), "{stderr}");
    let (code, _, stderr) = decswarm(&["plot", run.to_str().unwrap()]);
    assert_ne!(code, 0, "plot through a link: {stderr}");
    assert!(stderr.contains("symbolic link"), "{stderr}");
    assert_eq!(std::fs::read_to_string(secret.join("passwd")).unwrap(), "root:x:0:0");
    assert_eq!(secret.read_dir().unwrap().count(), 1, "nothing written beside the secret");
}
