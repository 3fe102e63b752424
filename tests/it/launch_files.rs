//! Every scenario in launch/ parses and validates, and sets up.

use decswarm_mission::scenario::Scenario;

#[test]
fn every_launch_file_parses() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("launch");
    let mut n = 0;
    for e in std::fs::read_dir(&dir).unwrap().flatten() {
        let p = e.path();
        if p.extension().is_some_and(|x| x == "toml") {
            let text = std::fs::read_to_string(&p).unwrap();
            let sc = Scenario::from_toml_str(&text).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            sc.setup().unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            assert_eq!(format!("{}.toml", sc.name), p.file_name().unwrap().to_string_lossy(), "name matches file");
            n += 1;
        }
    }
    assert!(n >= 12, "{n} launch files");
}

/// Every fusion scenario's target stays inside the sensor field, within 2 × sensor_radius
/// of its centre, for the whole run and for every seed a sweep gives it (1–10): each launch
/// file, and each sweep's base with the sweep's `[set]` (a noisy truth). The truth is
/// stepped by the world's own code, with no processes.
#[test]
fn every_fusion_target_stays_in_the_sensor_field() {
    use decswarm_mission::fusion::FusionWorld;
    use decswarm_mission::MissionScenario;
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("launch");
    let toml_files = |d: &std::path::Path| -> Vec<std::path::PathBuf> {
        let mut v: Vec<_> = std::fs::read_dir(d).unwrap().flatten().map(|e| e.path()).collect();
        v.retain(|p| p.extension().is_some_and(|x| x == "toml"));
        v
    };
    let mut scenarios: Vec<(String, String)> =
        toml_files(&dir).into_iter().map(|p| (p.display().to_string(), std::fs::read_to_string(&p).unwrap())).collect();
    for p in toml_files(&dir.join("sweeps")) {
        let sweep: toml::Table = toml::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
        let Some(set) = sweep.get("set").and_then(|s| s.as_table()).filter(|s| !s.is_empty()) else { continue };
        let base = dir.join("sweeps").join(sweep["base"].as_str().unwrap());
        let mut t: toml::Table = toml::from_str(&std::fs::read_to_string(&base).unwrap()).unwrap();
        for (k, v) in set {
            decswarm_mission::scenario::set_key(&mut t, k, v.clone()).unwrap();
        }
        scenarios.push((p.display().to_string(), toml::to_string(&t).unwrap()));
    }
    let mut checked = 0;
    for (p, text) in scenarios {
        let base = Scenario::from_toml_str(&text).unwrap();
        let MissionScenario::Fusion(fusion) = &base.mission else { continue };
        for seed in 1..=10 {
            let sc = Scenario { seed, ..base.clone() }.resolved();
            let f = &fusion.fusion;
            let (c, r) = (f.center, f.sensor_radius);
            let mut w = FusionWorld::new(&sc, f);
            let dead = vec![false; w.n()];
            let mut farthest: f64 = 0.0;
            for k in 0..sc.max_ticks {
                w.measurements(k, &dead);
                let [x, y] = w.truth_pos();
                farthest = farthest.max((x - c[0]).hypot(y - c[1]));
            }
            assert!(farthest <= 2.0 * r, "{p} seed {seed}: the target goes {farthest:.1} m out, past 2 × {r} m");
            checked += 1;
        }
    }
    assert!(checked >= 20, "{checked} fusion runs checked");
}

/// `decswarm run --set` edits the scenario before the run, as a sweep's `[set]` does: the
/// resolved scenario.toml shows it; a bad key or value exits 2 naming it, before anything
/// starts.
#[test]
fn set_edits_the_scenario_and_a_bad_one_is_named() {
    use crate::common::{decswarm, launch, tmpdir};
    let dir = tmpdir("set");
    let out = dir.join("run");
    let circle = launch("formation-circle.toml");
    let circle = circle.to_str().unwrap();
    let (code, _, stderr) = decswarm(&[
        "run",
        circle,
        "--out",
        out.to_str().unwrap(),
        "--set",
        "max_ticks=4",
        "--set",
        "uav.count=3",
        "--set",
        "formation.size=[80.0, 40.0]",
        "--set",
        "name=edited",
    ]);
    assert_eq!(code, 0, "{stderr}");
    let sc = decswarm_mission::scenario::Scenario::from_toml_str(
        &std::fs::read_to_string(out.join("scenario.toml")).unwrap(),
    )
    .unwrap();
    let decswarm_mission::MissionScenario::Formation(m) = &sc.mission else { panic!("a formation") };
    assert_eq!(
        (sc.max_ticks, m.uavs.uav.count, m.formation.size.clone(), sc.name.as_str()),
        (4, 3, vec![80.0, 40.0], "edited")
    );
    for (set, names) in [
        ("nbo.horizn=3", "horizn"),
        ("max_ticks=0", "max_ticks"),
        ("clock=sometimes", "clock"),
        ("=3", "--set"),
        ("net.uavs_per_process=0", "net.uavs_per_process"),
    ] {
        let (code, _, stderr) = decswarm(&["run", circle, "--out", dir.join("bad").to_str().unwrap(), "--set", set]);
        assert_eq!(code, 2, "--set {set}: {stderr}");
        assert!(stderr.contains(names) && stderr.contains("--set"), "--set {set}: {stderr}");
        assert!(!dir.join("bad").join("ticks.csv").exists(), "--set {set}: nothing ran");
    }
}

/// A file whose array holds a value too many, or a number too long to print, is refused
/// in one line naming the file and the full key, exit 2, before anything runs.
#[test]
fn a_wrong_length_array_and_a_huge_number_are_refused_naming_file_and_key() {
    use crate::common::{decswarm, tmpdir};
    let dir = tmpdir("arrays");
    for (name, text, says) in [
        ("wind", "[world.wind]\nmean = [1.0, 0.0, 5.0]\n", "line 2: `world.wind.mean` takes 2 values, not 3"),
        (
            "obstacle",
            "[[world.obstacles]]\ncenter = [300.0]\nradius = 2.0\n",
            "line 2: `world.obstacles[0].center` invalid length 1",
        ),
        ("huge", "dt = 1e308\n", "`dt` must lie in [0, 60], found 1e308"),
    ] {
        let f = dir.join(format!("{name}.toml"));
        std::fs::write(&f, text).unwrap();
        let out = dir.join(name);
        let (code, _, stderr) = decswarm(&["run", f.to_str().unwrap(), "--out", out.to_str().unwrap()]);
        assert_eq!(code, 2, "{name}: {stderr}");
        assert!(stderr.contains(&f.display().to_string()) && stderr.contains(says), "{name}: {stderr}");
        assert_eq!(stderr.trim_end().lines().count(), 1, "{name}: one line: {stderr}");
        assert!(!out.join("ticks.csv").exists(), "{name}: nothing ran");
    }
}
