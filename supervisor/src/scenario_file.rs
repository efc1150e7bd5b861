//! From a scenario argument (a file path or a built-in name) and `--set` overrides to a
//! checked [`Scenario`], with the file and line of every problem.

use std::fmt;

use ipc_types::scenario::Scenario;
use toml::de::{DeTable, DeValue};
use toml::Spanned;

/// The scenarios shipped in the binary: name and TOML text.
pub const BUILTINS: &[(&str, &str)] = &[
    ("paper-3", include_str!("builtin/paper-3.toml")),
    ("paper-7", include_str!("builtin/paper-7.toml")),
];

/// The default scenario of `fleet run`.
pub const DEFAULT_SCENARIO: &str = "paper-3";

/// One problem with a scenario, located as precisely as the input allows.
#[derive(Debug, Clone, PartialEq)]
pub struct ScenarioError {
    /// The file (or `builtin:NAME`) the scenario came from.
    pub file: String,
    /// 1-based line in that file, when the problem is in the file.
    pub line: Option<usize>,
    /// Where else the problem came from when not from a line (a `--set`, a default).
    pub origin: Option<String>,
    /// What is wrong and what to do.
    pub message: String,
}

impl fmt::Display for ScenarioError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match (self.line, &self.origin) {
            (Some(l), _) => write!(f, "{}:{}: {}", self.file, l, self.message),
            (None, Some(o)) => write!(f, "{}: {}: {}", self.file, o, self.message),
            (None, None) => write!(f, "{}: {}", self.file, self.message),
        }
    }
}

/// A `--set key=value` override, with the text it came from.
#[derive(Debug, Clone, PartialEq)]
pub struct Override {
    /// Dotted key path, e.g. `noise.ambient_level`.
    pub key: String,
    /// The value as TOML (a bare word that is not TOML is taken as a string).
    pub value: toml::Value,
    /// How the user wrote it, for messages.
    pub text: String,
}

impl Override {
    /// Parses `key=value`.
    pub fn parse(text: &str) -> Result<Self, String> {
        let (key, raw) = text
            .split_once('=')
            .ok_or_else(|| format!("--set {text:?}: expected key=value, e.g. --set seed=3"))?;
        let key = key.trim();
        if key.is_empty() || key.split('.').any(|p| p.is_empty()) {
            return Err(format!(
                "--set {text:?}: the key must be a dotted path such as noise.sensor_std"
            ));
        }
        let raw = raw.trim();
        let value = toml::from_str::<toml::Table>(&format!("v = {raw}"))
            .ok()
            .and_then(|mut t| t.remove("v"))
            .unwrap_or_else(|| toml::Value::String(raw.to_owned()));
        Ok(Self {
            key: key.to_owned(),
            value,
            text: format!("--set {text}"),
        })
    }

    /// An override that a dedicated flag stands for (`--seed 5` is `seed=5`).
    pub fn flag(key: &str, value: toml::Value, flag: &str) -> Self {
        Self {
            key: key.to_owned(),
            value,
            text: flag.to_owned(),
        }
    }
}

/// Reads the scenario named by `arg`: a file if one exists at that path, else a built-in.
pub fn read(arg: &str) -> Result<(String, String), ScenarioError> {
    let path = std::path::Path::new(arg);
    if path.exists() {
        return std::fs::read_to_string(path)
            .map(|t| (arg.to_owned(), t))
            .map_err(|e| ScenarioError {
                file: arg.to_owned(),
                line: None,
                origin: None,
                message: format!("cannot read the file: {e}"),
            });
    }
    if let Some((name, text)) = BUILTINS.iter().find(|(n, _)| *n == arg) {
        return Ok((format!("builtin:{name}"), (*text).to_owned()));
    }
    let names: Vec<&str> = BUILTINS.iter().map(|(n, _)| *n).collect();
    Err(ScenarioError {
        file: arg.to_owned(),
        line: None,
        origin: None,
        message: format!(
            "no such file, and no built-in scenario of that name (built-ins: {}; `fleet scenarios` lists them)",
            names.join(", ")
        ),
    })
}

fn line_of(text: &str, offset: usize) -> usize {
    text[..offset.min(text.len())].matches('\n').count() + 1
}

/// Parses, overrides and checks a scenario; every problem is returned, located.
pub fn parse(
    file: &str,
    text: &str,
    overrides: &[Override],
) -> Result<Scenario, Vec<ScenarioError>> {
    let err = |line: Option<usize>, origin: Option<String>, message: String| ScenarioError {
        file: file.to_owned(),
        line,
        origin,
        message,
    };
    // Syntax, unknown keys and wrong types, located by the parser's own spans.
    let mut scenario: Scenario = match toml::from_str(text) {
        Ok(s) => s,
        Err(e) => {
            let line = e.span().map(|s| line_of(text, s.start));
            return Err(vec![err(
                line,
                None,
                format!("{} (see SPEC §6 for the keys)", e.message().trim_end()),
            )]);
        }
    };
    if !overrides.is_empty() {
        let mut table: toml::Table = toml::from_str(text).expect("the text parsed a moment ago");
        for o in overrides {
            if let Err(m) = set_path(&mut table, &o.key, o.value.clone()) {
                return Err(vec![err(None, Some(o.text.clone()), m)]);
            }
        }
        scenario = match toml::Value::Table(table).try_into() {
            Ok(s) => s,
            Err(e) => {
                let texts: Vec<&str> = overrides.iter().map(|o| o.text.as_str()).collect();
                return Err(vec![err(
                    None,
                    Some(texts.join(", ")),
                    e.message().trim_end().to_owned(),
                )]);
            }
        };
    }
    let problems = scenario.problems();
    if problems.is_empty() {
        return Ok(scenario);
    }
    let doc = DeTable::parse(text).ok();
    Err(problems
        .into_iter()
        .map(|p| {
            let from_override = overrides.iter().rev().find(|o| {
                p.path == o.key
                    || p.path.starts_with(&format!("{}.", o.key))
                    || p.path.starts_with(&format!("{}[", o.key))
                    || o.key.starts_with(&format!("{}.", p.path))
            });
            let line = if from_override.is_some() {
                None
            } else {
                doc.as_ref()
                    .and_then(|d| locate(d, &p.path))
                    .map(|off| line_of(text, off))
            };
            let origin = match (line, from_override) {
                (Some(_), _) => None,
                (None, Some(o)) => Some(o.text.clone()),
                (None, None) => Some(format!("{} (a default: not set in the file)", p.path)),
            };
            let message = if line.is_some() {
                format!("{}: {}", p.path, p.message)
            } else {
                p.message
            };
            err(line, origin, message)
        })
        .collect())
}

/// Sets a dotted key path in a TOML table, creating tables on the way.
fn set_path(table: &mut toml::Table, key: &str, value: toml::Value) -> Result<(), String> {
    let parts: Vec<&str> = key.split('.').collect();
    let mut cur = table;
    for part in &parts[..parts.len() - 1] {
        let entry = cur
            .entry((*part).to_owned())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        cur = match entry {
            toml::Value::Table(t) => t,
            _ => return Err(format!("{part} is not a table, so {key} cannot be set")),
        };
    }
    cur.insert(parts[parts.len() - 1].to_owned(), value);
    Ok(())
}

/// The byte offset of the key at a problem path such as `robots.count`, `faults[1].robot`
/// or `robots.poses[2]`, or of the nearest enclosing thing the file does have.
fn locate(doc: &Spanned<DeTable<'_>>, path: &str) -> Option<usize> {
    let mut table = doc.get_ref();
    let mut best = None;
    let mut segments = path.split('.').peekable();
    while let Some(seg) = segments.next() {
        let (name, index) = match seg.split_once('[') {
            Some((n, rest)) => (n, rest.trim_end_matches(']').parse::<usize>().ok()),
            None => (seg, None),
        };
        let (key, value) = table.iter().find(|(k, _)| k.get_ref().as_ref() == name)?;
        best = Some(key.span().start);
        let mut value: &Spanned<DeValue<'_>> = value;
        if let Some(i) = index {
            match value.get_ref() {
                DeValue::Array(items) => {
                    let item = items.get(i)?;
                    best = Some(item.span().start);
                    value = item;
                }
                _ => return best,
            }
        }
        match value.get_ref() {
            DeValue::Table(t) if segments.peek().is_some() => table = t,
            _ => return best,
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    fn errors(text: &str, overrides: &[&str]) -> Vec<ScenarioError> {
        let o: Vec<Override> = overrides
            .iter()
            .map(|s| Override::parse(s).unwrap())
            .collect();
        parse("s.toml", text, &o).unwrap_err()
    }

    #[test]
    fn builtins_parse_and_check_clean() {
        for (name, text) in BUILTINS {
            let s = parse(name, text, &[]).unwrap_or_else(|e| panic!("{name}: {e:?}"));
            assert_eq!(s.name, *name);
        }
    }

    #[test]
    fn every_scenario_file_of_the_repository_parses_and_checks_clean() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios");
        let mut n = 0;
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                let text = std::fs::read_to_string(&path).unwrap();
                let file = path.display().to_string();
                let s = parse(&file, &text, &[]).unwrap_or_else(|e| panic!("{file}: {e:?}"));
                // Each file is named after its scenario.
                assert_eq!(path.file_stem().unwrap().to_str(), Some(s.name.as_str()));
                n += 1;
            }
        }
        // The thirty scenarios not tuned on (docs/results.md).
        assert!(n >= 30, "{n} scenario files in {dir}");
    }

    #[test]
    fn an_unknown_key_is_reported_at_its_line() {
        let e = errors("name = \"x\"\n\n[robots]\ncuont = 3\n", &[]);
        assert_eq!(e[0].line, Some(4), "{e:?}");
        assert!(e[0].message.contains("cuont"), "{}", e[0]);
    }

    #[test]
    fn a_bad_value_is_reported_at_its_line() {
        let e = errors("name = \"x\"\n[robots]\ncount = \"three\"\n", &[]);
        assert_eq!(e[0].line, Some(3), "{e:?}");
        let e = errors("name = \"x\"\ndt_s = 0.0\n", &[]);
        assert_eq!(e[0].line, Some(2), "{e:?}");
        assert!(e[0].to_string().starts_with("s.toml:2: dt_s:"), "{}", e[0]);
    }

    #[test]
    fn an_impossible_fault_is_reported_at_its_entry() {
        let text = "name = \"x\"\n[[faults]]\nkind = \"kill\"\nrobot = 1\nat_s = 1.0\n\n[[faults]]\nkind = \"kill\"\nrobot = 9\nat_s = 2.0\n";
        let e = errors(text, &[]);
        assert_eq!(e[0].line, Some(9), "{e:?}");
    }

    #[test]
    fn overrides_apply_and_are_checked_like_the_file() {
        let o = [
            Override::parse("robots.count=5").unwrap(),
            Override::parse("controller.kind=esc").unwrap(),
        ];
        let s = parse("s.toml", "name = \"x\"\n", &o).unwrap();
        assert_eq!(s.robots.count, 5);
        assert_eq!(s.controller.kind, ipc_types::scenario::ControllerKind::Esc);
        let e = errors("name = \"x\"\n", &["robots.count=0"]);
        assert_eq!(
            e[0].origin.as_deref(),
            Some("--set robots.count=0"),
            "{e:?}"
        );
        let e = errors("name = \"x\"\n", &["robots.cuont=2"]);
        assert!(e[0].message.contains("cuont"), "{e:?}");
    }

    #[test]
    fn a_missing_name_is_an_error() {
        let e = errors("seed = 3\n", &[]);
        assert!(e[0].message.contains("name"), "{e:?}");
    }
}
