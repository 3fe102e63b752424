//! `decswarm solve --input FILE`: NBO on recorded states, for debugging a controller.
//!
//! Input: one instance object or an array of them:
//! `{"problem": "formation", "params": {...}, "uavs": [{"x", "y", "v", "heading", "goal"}, ...]}`.
//! `uavs[0]` decides; the others are optimised jointly with it. Every `params` key is
//! optional and defaults to DESIGN.md's value. Output: one JSON object per instance per line,
//! `{"controls": [[[f, phi] × H] per UAV], "cost", "solve_us", "iterations", "status"}`.

use std::io::Write;
use std::path::PathBuf;

use decswarm_core::nbo::{Env, NboProblem, NboSolver, NboWeights, Objective, SolverOptions};
use decswarm_core::{UavParams, UavState};
use serde::Deserialize;
use serde_json::{json, Value};

use super::CmdError;

#[derive(clap::Args)]
pub struct Args {
    /// JSON file with one instance or an array of instances ("-" for standard input).
    #[arg(long)]
    input: PathBuf,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Instance {
    problem: String,
    #[serde(default)]
    params: Params,
    uavs: Vec<Uav>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields, default)]
struct Params {
    dt: f64,
    g: f64,
    v_min: f64,
    v_max: f64,
    v_turn_min: f64,
    f_max: f64,
    phi_max: f64,
    horizon: usize,
    w1: f64,
    w2: f64,
    d_coll: f64,
    /// Solver settings beyond the fixed format; all optional.
    max_iterations: usize,
    tolerance: f64,
    deadline_ms: f64,
}

impl Default for Params {
    fn default() -> Self {
        let k = UavParams::default();
        let w = NboWeights::default();
        let s = SolverOptions::default();
        Params {
            dt: k.dt,
            g: k.g,
            v_min: k.v_min,
            v_max: k.v_max,
            v_turn_min: k.v_turn_min,
            f_max: k.f_max,
            phi_max: k.phi_max,
            horizon: w.horizon,
            w1: w.w1,
            w2: w.w2,
            d_coll: w.d_coll,
            max_iterations: s.max_iterations,
            tolerance: s.tolerance,
            deadline_ms: s.deadline_ms,
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Uav {
    x: f64,
    y: f64,
    v: f64,
    heading: f64,
    goal: [f64; 2],
}

pub fn run(args: Args) -> Result<(), CmdError> {
    let name = args.input.display().to_string();
    let text = if name == "-" {
        std::io::read_to_string(std::io::stdin())?
    } else {
        std::fs::read_to_string(&args.input).map_err(|e| CmdError::input(format!("cannot read {name}: {e}")))?
    };
    let value: Value =
        serde_json::from_str(&text).map_err(|e| CmdError::input(format!("{name}: malformed JSON: {e}")))?;
    let items = match value {
        Value::Array(a) => a,
        v => vec![v],
    };
    if items.is_empty() {
        return Err(CmdError::input(format!("{name}: the array holds no instance")));
    }
    // Parse and validate everything first, so that a bad instance prints nothing at all.
    let mut problems = Vec::with_capacity(items.len());
    for (i, item) in items.into_iter().enumerate() {
        let inst: Instance =
            serde_json::from_value(item).map_err(|e| CmdError::input(format!("{name}: instance {i}: {e}")))?;
        problems.push(to_problem(inst).map_err(|e| CmdError::input(format!("{name}: instance {i}: {e}")))?);
    }
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    for (p, opts) in problems {
        let mut solver = NboSolver::new(opts);
        let sol = solver.solve_cold(&p);
        let controls: Vec<Vec<[f64; 2]>> =
            sol.controls.iter().map(|cs| cs.iter().map(|c| [c.f, c.phi]).collect()).collect();
        let line = json!({
            "controls": controls,
            "cost": sol.cost,
            "solve_us": sol.solve_us,
            "iterations": sol.iterations,
            "status": sol.status.as_str(),
        });
        writeln!(out, "{line}")?;
    }
    Ok(())
}

fn to_problem(inst: Instance) -> Result<(NboProblem, SolverOptions), String> {
    if inst.problem != "formation" {
        return Err(format!("`problem` is \"{}\"; the only problem is \"formation\"", inst.problem));
    }
    let p = &inst.params;
    for (k, v) in [("tolerance", p.tolerance), ("deadline_ms", p.deadline_ms)] {
        if !v.is_finite() || v < 0.0 {
            return Err(format!("`params.{k}` must be a finite number ≥ 0"));
        }
    }
    if p.tolerance == 0.0 {
        return Err("`params.tolerance` must be positive".into());
    }
    let kin = UavParams {
        climb_max: 0.0,
        dt: p.dt,
        g: p.g,
        v_min: p.v_min,
        v_max: p.v_max,
        v_turn_min: p.v_turn_min,
        f_max: p.f_max,
        phi_max: p.phi_max,
    };
    let weights = NboWeights { horizon: p.horizon, w1: p.w1, w2: p.w2, d_coll: p.d_coll, ..NboWeights::default() };
    for (i, u) in inst.uavs.iter().enumerate() {
        if !u.goal.iter().all(|g| g.is_finite()) {
            return Err(format!("`uavs[{i}].goal` must be finite"));
        }
    }
    let problem = NboProblem {
        env: Env::default(),
        kin,
        weights,
        uavs: inst.uavs.iter().map(|u| UavState { z: 0.0, x: u.x, y: u.y, v: u.v, heading: u.heading }).collect(),
        objective: Objective::formation_2d(inst.uavs.iter().map(|u| u.goal)),
    };
    problem.validate().map_err(|e| {
        // The kinematics' and weights' keys are under `params` in the input.
        let whole = ["uavs", "goals", "tracks"].iter().any(|k| e.key.starts_with(k));
        if whole { e } else { e.under("params") }.to_string()
    })?;
    let opts = SolverOptions {
        max_iterations: p.max_iterations.max(1),
        tolerance: p.tolerance,
        deadline_ms: p.deadline_ms,
        ..SolverOptions::default()
    };
    Ok((problem, opts))
}
