//! `decswarm solve` end to end on the real binary.

use std::io::Write;
use std::process::{Command, Stdio};

fn solve(input: &str) -> (i32, String, String) {
    let dir = std::env::temp_dir().join(format!("decswarm-solve-{}-{}", std::process::id(), rand_suffix()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("in.json");
    std::fs::File::create(&path).unwrap().write_all(input.as_bytes()).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_decswarm"))
        .args(["solve", "--input"])
        .arg(&path)
        .stdin(Stdio::null())
        .output()
        .unwrap();
    std::fs::remove_dir_all(&dir).ok();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
}

fn rand_suffix() -> u128 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_nanos()
}

const PAIR: &str = r#"{"problem": "formation",
 "params": {"dt": 0.5, "g": 9.81, "v_min": 0.0, "v_max": 20.0, "v_turn_min": 1.0,
            "f_max": 5.0, "phi_max": 0.7853981633974483, "horizon": 7,
            "w1": 1.0, "w2": 100.0, "d_coll": 10.0},
 "uavs": [{"x": 0.0, "y": 0.0, "v": 5.0, "heading": 0.3, "goal": [300.0, 310.0]},
          {"x": 6.0, "y": 2.0, "v": 5.0, "heading": 0.3, "goal": [250.0, 320.0]}]}"#;

#[test]
fn solves_one_object_and_an_array_in_order() {
    let (code, out, err) = solve(PAIR);
    assert_eq!(code, 0, "{err}");
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(lines.len(), 1);
    let v: serde_json::Value = serde_json::from_str(lines[0]).unwrap();
    let controls = v["controls"].as_array().unwrap();
    assert_eq!(controls.len(), 2, "own and neighbour controls");
    for c in controls {
        let steps = c.as_array().unwrap();
        assert_eq!(steps.len(), 7);
        for s in steps {
            let f = s[0].as_f64().unwrap();
            let phi = s[1].as_f64().unwrap();
            assert!(f.abs() <= 5.0 + 1e-9 && phi.abs() <= std::f64::consts::FRAC_PI_4 + 1e-9);
        }
    }
    assert!(v["cost"].as_f64().unwrap() > 0.0);
    assert!(v["solve_us"].as_f64().unwrap() > 0.0);
    assert!(v["iterations"].as_u64().is_some());
    assert!(["converged", "max_iterations", "deadline"].contains(&v["status"].as_str().unwrap()));
    // Heading for goals up and to the right: the first control accelerates.
    assert!(controls[0][0][0].as_f64().unwrap() > 0.0);

    let single = r#"{"problem": "formation", "uavs": [{"x": 0, "y": 0, "v": 0, "heading": 0, "goal": [-100, 0]}]}"#;
    let (code, out, err) = solve(&format!("[{PAIR}, {single}]"));
    assert_eq!(code, 0, "{err}");
    let lines: Vec<serde_json::Value> = out.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines.len(), 2);
    assert_eq!(lines[0]["controls"].as_array().unwrap().len(), 2);
    assert_eq!(lines[1]["controls"].as_array().unwrap().len(), 1);
}

#[test]
fn bad_input_is_one_line_and_exit_2() {
    let uav = r#"{"x": 0, "y": 0, "v": 1, "heading": 0, "goal": [1, 1]}"#;
    let cases = [
        ("{\"problem\": ", "malformed JSON"),
        (r#"{"problem": "formation"}"#, "uavs"),
        (r#"{"problem": "formation", "uavs": [{"x": 0, "y": 0, "v": 1, "goal": [1, 1]}]}"#, "heading"),
        (&*format!(r#"{{"problem": "formation", "params": {{"v_max": 1, "v_min": 2}}, "uavs": [{uav}]}}"#), "v_max"),
        (&*format!(r#"{{"problem": "formation", "params": {{"horizon": 0}}, "uavs": [{uav}]}}"#), "horizon"),
        (r#"{"problem": "formation", "uavs": []}"#, "uavs"),
        (r#"{"problem": "formation", "uavs": [{"x": NaN, "y": 0, "v": 1, "heading": 0, "goal": [1, 1]}]}"#, "JSON"),
        (&*format!(r#"{{"problem": "formation", "params": {{"w3": 1}}, "uavs": [{uav}]}}"#), "w3"),
        (&*format!(r#"{{"problem": "flocking", "uavs": [{uav}]}}"#), "problem"),
    ];
    for (input, needle) in cases {
        let (code, out, err) = solve(input);
        assert_eq!(code, 2, "input {input}: {err}");
        assert!(out.is_empty(), "nothing on stdout for {input}");
        assert_eq!(err.trim_end().lines().count(), 1, "one line for {input}: {err}");
        assert!(err.contains(needle), "{input}: {err} should name {needle}");
        assert!(!err.contains("panicked"), "{err}");
    }
}
