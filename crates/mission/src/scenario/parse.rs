//! Reading a scenario file: TOML, the sections of its mission only, and errors that name
//! the line and the dotted key.

use super::{Common, Mission, Scenario};
use decswarm_core::error::ScenarioError;

impl Scenario {
    /// Parses TOML and validates it. An error names the line and the dotted key, but not
    /// the file, which the caller adds ([`ScenarioError::in_file`]). A section of another
    /// mission (`[fusion]` in a formation scenario) is an error, not ignored.
    pub fn from_toml_str(text: &str) -> Result<Scenario, ScenarioError> {
        let doc = toml_edit::ImDocument::parse(text).map_err(|e| syntax_error(text, &e))?;
        let common: Common = toml::from_str(text).map_err(|e| describe_toml_error(text, &e))?;
        top_level_keys(text, &doc, common.mission)?;
        let mission = common.mission.read(text).map_err(|e| describe_toml_error(text, &e))?;
        let s = Scenario::from_parts(common, mission);
        extra_values(text, &doc, &s)?;
        s.validate().map_err(|e| {
            let line = line_of_key(text, &doc, &e.key);
            ScenarioError { line, ..ScenarioError::from(e) }
        })?;
        Ok(s)
    }
}

/// A toml error as a [`ScenarioError`]: the line, the key on it, and the message.
pub(super) fn describe_toml_error(text: &str, e: &toml::de::Error) -> ScenarioError {
    located(text, e.span(), e.message())
}

/// A TOML syntax error, the same way.
fn syntax_error(text: &str, e: &toml_edit::TomlError) -> ScenarioError {
    located(text, e.span(), e.message())
}

fn located(text: &str, span: Option<std::ops::Range<usize>>, message: &str) -> ScenarioError {
    let reason = message.trim().trim_end_matches('.').replace('\n', " ");
    let Some(span) = span else { return ScenarioError::new(reason) };
    let line_no = line_at(text, span.start);
    // The full dotted key of the value the error is in, where the text parses; else the
    // key written on its line.
    let key = toml_edit::ImDocument::parse(text).ok().and_then(|doc| key_at(doc.as_item(), span.start)).or_else(|| {
        let line = text.lines().nth(line_no - 1).unwrap_or("");
        let key = line.split('=').next().unwrap_or("").trim();
        (line.contains('=') && !key.is_empty()).then(|| key.to_string())
    });
    ScenarioError { file: None, line: Some(line_no), key, reason }
}

/// The dotted key (`world.obstacles[1].center`) of the innermost value at a byte offset.
fn key_at(item: &toml_edit::Item, offset: usize) -> Option<String> {
    fn join(path: &str, k: &str) -> String {
        if path.is_empty() {
            k.to_string()
        } else {
            format!("{path}.{k}")
        }
    }
    fn table<'a>(
        entries: impl Iterator<Item = (&'a str, &'a toml_edit::Item)>,
        path: &str,
        offset: usize,
    ) -> Option<String> {
        entries.into_iter().find_map(|(k, v)| walk(v, &join(path, k), offset))
    }
    fn value(v: &toml_edit::Value, path: &str, offset: usize) -> Option<String> {
        let inside = v.span().is_some_and(|s| s.contains(&offset));
        match v {
            toml_edit::Value::Array(a) => {
                let inner = a.iter().enumerate().find_map(|(i, v)| value(v, &format!("{path}[{i}]"), offset));
                inner.or_else(|| inside.then(|| path.to_string()))
            }
            toml_edit::Value::InlineTable(t) => {
                let inner = t.iter().find_map(|(k, v)| value(v, &join(path, k), offset));
                inner.or_else(|| inside.then(|| path.to_string()))
            }
            _ => inside.then(|| path.to_string()),
        }
    }
    fn walk(item: &toml_edit::Item, path: &str, offset: usize) -> Option<String> {
        match item {
            toml_edit::Item::Table(t) => table(t.iter(), path, offset),
            toml_edit::Item::ArrayOfTables(a) => {
                a.iter().enumerate().find_map(|(i, t)| table(t.iter(), &format!("{path}[{i}]"), offset))
            }
            toml_edit::Item::Value(v) => value(v, path, offset),
            toml_edit::Item::None => None,
        }
    }
    walk(item, "", offset).filter(|k| !k.is_empty())
}

/// An array in the file longer than the value it was read into (a third value in a
/// 2-value `world.wind.mean`) is refused, not cut short: the scenario as read, written
/// back, has each array at the length it keeps.
fn extra_values(text: &str, doc: &toml_edit::ImDocument<&str>, s: &Scenario) -> Result<(), ScenarioError> {
    fn value(v: &toml_edit::Value, kept: &toml::Value, path: &str) -> Option<(String, usize, usize, usize)> {
        match (v, kept) {
            (toml_edit::Value::Array(a), toml::Value::Array(k)) => {
                if a.len() > k.len() {
                    let at = a.get(k.len()).and_then(|v| v.span()).or(a.span()).map_or(0, |s| s.start);
                    return Some((path.to_string(), at, k.len(), a.len()));
                }
                a.iter().zip(k).enumerate().find_map(|(i, (v, k))| value(v, k, &format!("{path}[{i}]")))
            }
            (toml_edit::Value::InlineTable(t), toml::Value::Table(k)) => {
                t.iter().find_map(|(name, v)| value(v, k.get(name)?, &format!("{path}.{name}")))
            }
            _ => None,
        }
    }
    fn walk(item: &toml_edit::Item, kept: &toml::Value, path: &str) -> Option<(String, usize, usize, usize)> {
        let under = |k: &str| if path.is_empty() { k.to_string() } else { format!("{path}.{k}") };
        match (item, kept) {
            (toml_edit::Item::Table(t), toml::Value::Table(k)) => {
                t.iter().find_map(|(name, v)| walk(v, k.get(name)?, &under(name)))
            }
            (toml_edit::Item::ArrayOfTables(a), toml::Value::Array(k)) => {
                a.iter().zip(k).enumerate().find_map(|(i, (t, k))| {
                    let toml::Value::Table(k) = k else { return None };
                    t.iter().find_map(|(name, v)| walk(v, k.get(name)?, &format!("{path}[{i}].{name}")))
                })
            }
            (toml_edit::Item::Value(v), k) => value(v, k, path),
            _ => None,
        }
    }
    let Ok(kept) = toml::from_str::<toml::Table>(&s.to_toml()) else { return Ok(()) };
    match walk(doc.as_item(), &toml::Value::Table(kept), "") {
        None => Ok(()),
        Some((key, at, keeps, has)) => Err(ScenarioError {
            file: None,
            line: Some(line_at(text, at)),
            key: Some(key),
            reason: format!("takes {keeps} values, not {has}"),
        }),
    }
}

/// The 1-based line of a byte offset.
fn line_at(text: &str, offset: usize) -> usize {
    text[..offset.min(text.len())].matches('\n').count() + 1
}

/// The line a dotted key (`uav.start.size[0]`, `faults[2].p`) stands on, or the line of the
/// nearest enclosing key that is written out (a default has no line).
fn line_of_key(text: &str, doc: &toml_edit::ImDocument<&str>, key: &str) -> Option<usize> {
    let mut item: &toml_edit::Item = doc.as_item();
    let mut found = None;
    for part in key.split('.') {
        let (name, index) = match part.split_once('[') {
            Some((n, i)) => (n, i.trim_end_matches(']').parse::<usize>().ok()),
            None => (part, None),
        };
        let Some((k, next)) = item.as_table_like().and_then(|t| t.get_key_value(name)) else { break };
        found = k.span().or(found);
        item = next;
        if let Some(i) = index {
            match item {
                toml_edit::Item::ArrayOfTables(a) => match a.get(i) {
                    Some(t) => return line_in_table(text, t, key, found),
                    None => break,
                },
                toml_edit::Item::Value(toml_edit::Value::Array(a)) => {
                    found = a.get(i).and_then(|v| v.span()).or(found);
                    break;
                }
                _ => break,
            }
        }
    }
    found.map(|s| line_at(text, s.start))
}

/// The rest of a dotted key inside one table of an array of tables (`[[faults]]`).
fn line_in_table(
    text: &str,
    table: &toml_edit::Table,
    key: &str,
    found: Option<std::ops::Range<usize>>,
) -> Option<usize> {
    let rest = key.split_once("].").map(|(_, r)| r).unwrap_or("");
    let span = table.get_key_value(rest).and_then(|(k, _)| k.span()).or(found);
    span.map(|s| line_at(text, s.start))
}

/// Every top-level key is a common key or one of the mission's sections. A section of
/// another mission is refused as such; either way the error names the key and its line.
fn top_level_keys(text: &str, doc: &toml_edit::ImDocument<&str>, mission: Mission) -> Result<(), ScenarioError> {
    let root = doc.as_table();
    for (key, _) in root.iter() {
        if Common::KEYS.contains(&key) || mission.sections().contains(&key) {
            continue;
        }
        let owners: Vec<&str> = Mission::ALL.iter().filter(|m| m.sections().contains(&key)).map(|m| m.name()).collect();
        let line = root.key(key).and_then(|k| k.span()).map(|s| line_at(text, s.start));
        let name = mission.name();
        let reason = if owners.is_empty() {
            let mut keys: Vec<&str> = Common::KEYS.to_vec();
            keys.extend(mission.sections());
            format!("is not a key of a {name} scenario, which has {}", keys.join(", "))
        } else {
            format!(
                "is a section of {} scenarios, and this is a {name} scenario (`mission = \"{name}\"`): remove it",
                owners.join(" and "),
            )
        };
        return Err(ScenarioError { file: None, line, key: Some(key.to_string()), reason });
    }
    Ok(())
}
