//! Editing a scenario before it is read: `decswarm run --set KEY=VALUE` and a sweep's
//! `[set]` and `[[vary]]` keys, as dotted keys and TOML values.

use std::path::Path;

use decswarm_core::error::{FieldError, ScenarioError};

/// Sets a dotted key (`fusion.graph.pe`) in a TOML table, creating tables on the way. A
/// table value is merged into an existing table (a formation shape with its size);
/// anything else replaces.
pub fn set_key(t: &mut toml::Table, key: &str, v: toml::Value) -> Result<(), FieldError> {
    let parts: Vec<&str> = key.split('.').collect();
    let mut cur = t;
    for p in &parts[..parts.len() - 1] {
        let e = cur.entry(p.to_string()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
        cur = e.as_table_mut().ok_or_else(|| FieldError::new(*p, "is not a table"))?;
    }
    let last = parts[parts.len() - 1];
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

/// The scenario text of `file` with each `KEY=VALUE` of `sets` applied in order. A value
/// is TOML, or else the text as a string (so `clock=realtime` needs no quotes).
pub fn apply_sets(text: &str, file: &Path, sets: &[String]) -> Result<String, ScenarioError> {
    let mut table: toml::Table =
        toml::from_str(text).map_err(|e| super::parse::describe_toml_error(text, &e).in_file(file))?;
    for s in sets {
        let Some((key, value)) = s.split_once('=') else {
            return Err(ScenarioError::new(format!("--set {s}: expected KEY=VALUE, e.g. --set clock=realtime")));
        };
        let key = key.trim();
        if key.is_empty() || key.split('.').any(|p| p.is_empty()) {
            return Err(ScenarioError::new(format!("--set {s}: `{key}` is not a dotted key")));
        }
        let value = toml::from_str::<toml::Table>(&format!("v = {value}"))
            .ok()
            .and_then(|mut t| t.remove("v"))
            .unwrap_or_else(|| toml::Value::String(value.to_string()));
        set_key(&mut table, key, value).map_err(|e| ScenarioError::new(format!("--set {s}: {e}")))?;
    }
    toml::to_string(&table).map_err(|e| ScenarioError::new(format!("{}: {e}", file.display())))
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
    fn sets_apply_in_order_and_bad_ones_name_themselves() {
        let f = Path::new("a.toml");
        let text = apply_sets("seed = 1\n", f, &["seed=4".into(), "clock=realtime".into()]).unwrap();
        let t: toml::Table = toml::from_str(&text).unwrap();
        assert_eq!((t["seed"].as_integer(), t["clock"].as_str()), (Some(4), Some("realtime")));
        assert!(apply_sets("", f, &["seed".into()]).unwrap_err().to_string().contains("expected KEY=VALUE"));
        assert!(apply_sets("", f, &["a..b=1".into()]).unwrap_err().to_string().contains("not a dotted key"));
        assert!(apply_sets("x = \n", f, &[]).unwrap_err().to_string().starts_with("a.toml: line 1"));
    }
}
