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
            set_key(&mut table, &v.key, v.values[i].clone()).map_err(|e| format!("`{}`: {e}", v.key))?;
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

/// Sets a dotted key (`fusion.graph.pe`) in a TOML table, creating tables on the way.
pub fn set_key(t: &mut toml::Table, key: &str, v: toml::Value) -> Result<(), String> {
    let parts: Vec<&str> = key.split('.').collect();
    let mut cur = t;
    for p in &parts[..parts.len() - 1] {
        let e = cur.entry(p.to_string()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
        cur = e.as_table_mut().ok_or_else(|| format!("`{p}` is not a table"))?;
    }
    let last = parts[parts.len() - 1];
    // A table value is merged into an existing table (a formation shape with its size),
    // anything else replaces.
    match (cur.get_mut(last), v) {
        (Some(toml::Value::Table(old)), toml::Value::Table(new)) => {
            for (k, x) in new {
                old.insert(k, x);
            }
        }
        (_, v) => {
            cur.insert(last.to_string(), v);
        }
    }
    Ok(())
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
    fn dotted_keys_create_tables_and_merge_them() {
        let mut t: toml::Table = toml::from_str("[formation]\nshape = \"circle\"\nradius = 50.0\n").unwrap();
        set_key(&mut t, "fusion.graph.pe", toml::Value::Float(0.3)).unwrap();
        assert_eq!(t["fusion"]["graph"]["pe"].as_float(), Some(0.3));
        let size: toml::Table = toml::from_str("shape = \"square\"").unwrap();
        set_key(&mut t, "formation", toml::Value::Table(size)).unwrap();
        assert_eq!(t["formation"]["shape"].as_str(), Some("square"));
        assert_eq!(t["formation"]["radius"].as_float(), Some(50.0), "merged, not replaced");
        assert!(set_key(&mut t, "formation.shape.x", toml::Value::Integer(1)).is_err(), "a string is not a table");
    }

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
