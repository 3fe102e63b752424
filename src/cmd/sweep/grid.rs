//! The grid: every combination of the varied values, each seed of it a run, and the
//! dotted-key TOML editing that makes each run's scenario.

use std::path::{Path, PathBuf};

use super::spec::{SweepFile, Vary};

/// One run of the grid.
#[derive(Clone)]
pub struct Job {
    /// "key=value key=value", the point's name in results.csv.
    pub point: String,
    /// The varied values' names, in `[[vary]]` order.
    pub values: Vec<String>,
    pub rep: u64,
    pub seed: u64,
    pub run_id: String,
    pub scenario: String,
    pub dir: PathBuf,
}

impl Job {
    /// Where the job is, for an error message.
    pub fn at(&self) -> &str {
        if self.point.is_empty() {
            "the base"
        } else {
            &self.point
        }
    }
}

/// Every combination of value indices, the first key varying slowest.
pub fn grid(vary: &[Vary]) -> Vec<Vec<usize>> {
    let mut out = vec![vec![]];
    for v in vary {
        out = out.into_iter().flat_map(|c| (0..v.values.len()).map(move |i| [c.clone(), vec![i]].concat())).collect();
    }
    out
}

/// The runs of a sweep: each point of the grid, `seeds` times, under `dir/runs/`.
pub fn jobs(spec: &SweepFile, base: &toml::Table, dir: &Path) -> Result<Vec<Job>, String> {
    let base_seed = base.get("seed").and_then(|v| v.as_integer()).unwrap_or(1) as u64;
    let mut jobs = vec![];
    for combo in grid(&spec.vary) {
        let mut table = base.clone();
        let mut labels = vec![];
        for (v, &i) in spec.vary.iter().zip(&combo) {
            decswarm_mission::scenario::set_key(&mut table, &v.key, v.values[i].clone())
                .map_err(|e| format!("`{}`: {e}", v.key))?;
            labels.push(value_name(v, i));
        }
        let point: String =
            spec.vary.iter().zip(&labels).map(|(v, l)| format!("{}={l}", v.key)).collect::<Vec<_>>().join(" ");
        for rep in 0..spec.seeds.max(1) {
            let mut t = table.clone();
            let seed = base_seed + rep;
            t.insert("seed".into(), toml::Value::Integer(seed as i64));
            t.insert("name".into(), toml::Value::String(spec.name.clone()));
            let scenario = toml::to_string(&t).map_err(|e| e.to_string())?;
            let run_id = format!("{}-{:08x}-r{rep}", spec.name, decswarm_core::fnv(&point) as u32);
            jobs.push(Job {
                point: point.clone(),
                values: labels.clone(),
                rep,
                seed,
                dir: dir.join("runs").join(&run_id),
                run_id,
                scenario,
            });
        }
    }
    Ok(jobs)
}

/// A value's display name: its `names` entry, or the value itself.
pub fn value_name(v: &Vary, i: usize) -> String {
    if let Some(n) = v.names.get(i) {
        return n.clone();
    }
    match &v.values[i] {
        toml::Value::String(s) => s.clone(),
        toml::Value::Integer(n) => n.to_string(),
        toml::Value::Float(f) => format!("{f}"),
        toml::Value::Boolean(b) => b.to_string(),
        other => other.to_string(),
    }
}

/// A TOML value as results.csv and `only` filters write it: strings bare.
pub fn plain(v: &toml::Value) -> String {
    match v {
        toml::Value::String(x) => x.clone(),
        other => other.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_grid_varies_the_first_key_slowest() {
        let v = |n: i64| Vary {
            key: "k".into(),
            values: (0..n).map(toml::Value::Integer).collect(),
            names: vec![],
            at: vec![],
        };
        assert_eq!(grid(&[v(2), v(3)]), vec![vec![0, 0], vec![0, 1], vec![0, 2], vec![1, 0], vec![1, 1], vec![1, 2]]);
        assert_eq!(grid(&[]), vec![Vec::<usize>::new()]);
    }
}
