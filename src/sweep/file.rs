//! Sweep files (TOML): a command, a grid of values, fixed options, explicit extra cells and
//! overrides. Parsing keeps every key's line, so an error names the file, the line and the key.
//!
//! ```toml
//! name = "table1"
//! command = "train"
//! [grid]                     # every combination is one cell, in the order of the keys
//! bench = ["magnetic-sup", "acc"]
//! seed = [0, 1, 2]
//! [options]                  # the same for every cell
//! iters = 3000
//! [[cells]]                  # cells beyond the grid: options apply, grid keys may be given
//! bench = "cartpole"
//! seed = 0
//! [[override]]               # keys set on every cell that matches `when`
//! when = { bench = "acc" }
//! iters = 500
//! ```
//!
//! Every key other than `name`, `command`, `description` and the four tables is an argument or
//! flag of the command, spelt as its long flag (`learning-rate`) or with underscores
//! (`learning_rate`). Whether the command accepts a key and its value is checked by the caller
//! (see [`super::plan`]), before anything runs.

use std::fmt;
use std::path::Path;

use serde::Deserialize;
use toml::Spanned;

use super::SweepError;

/// Largest number of cells a sweep file may expand to.
pub const MAX_CELLS: usize = 100_000;

/// One value of a key: what a command line can carry.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(untagged)]
pub enum SweepValue {
    Bool(bool),
    Int(i64),
    Float(f64),
    Str(String),
}

impl fmt::Display for SweepValue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SweepValue::Bool(b) => write!(f, "{b}"),
            SweepValue::Int(i) => write!(f, "{i}"),
            // Rust's shortest round-trip form: the command reads back the same f64.
            SweepValue::Float(x) => write!(f, "{x:?}"),
            SweepValue::Str(s) => f.write_str(s),
        }
    }
}

/// A key with the line it was written on.
#[derive(Debug, Clone, PartialEq)]
pub struct Key {
    pub name: String,
    pub line: usize,
}

/// A value (or, in `[options]` only, a list for a flag that takes several) for one key.
#[derive(Debug, Clone, PartialEq)]
pub struct Setting {
    pub key: Key,
    pub values: Vec<SweepValue>,
}

/// One cell before validation: its settings in column order (grid keys first, in the file's
/// order), with the line of each.
#[derive(Debug, Clone, PartialEq)]
pub struct CellSpec {
    pub settings: Vec<Setting>,
    /// Where the cell comes from, for error messages: "the grid" or `"[[cells]] entry 2"`.
    pub origin: String,
    /// How many leading settings name the cell (its grid values, or the keys its `[[cells]]`
    /// entry sets); options and overrides follow them.
    pub identity: usize,
}

impl CellSpec {
    pub fn get(&self, key: &str) -> Option<&Setting> {
        self.settings.iter().find(|s| same_key(&s.key.name, key))
    }
}

/// A parsed sweep file.
#[derive(Debug, Clone)]
pub struct SweepFile {
    pub name: String,
    pub command: Key,
    pub description: Option<String>,
    /// The grid's keys in the file's order: the columns of `results.csv`.
    pub grid_keys: Vec<String>,
    pub cells: Vec<CellSpec>,
}

type SpannedTable = Vec<(Spanned<String>, Spanned<toml::Value>)>;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFile {
    name: Spanned<String>,
    command: Spanned<String>,
    #[serde(default)]
    description: Option<String>,
    #[serde(default)]
    grid: Option<Spanned<RawTable>>,
    #[serde(default)]
    options: Option<Spanned<RawTable>>,
    #[serde(default)]
    cells: Vec<Spanned<RawTable>>,
    #[serde(default, rename = "override")]
    overrides: Vec<Spanned<RawTable>>,
}

/// A table whose keys keep their spans (a map deserialized into pairs, in any order).
#[derive(Clone)]
struct RawTable(SpannedTable);

impl<'de> Deserialize<'de> for RawTable {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Visit;
        impl<'de> serde::de::Visitor<'de> for Visit {
            type Value = RawTable;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a table of keys and values")
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(
                self,
                mut m: A,
            ) -> Result<RawTable, A::Error> {
                let mut pairs = Vec::new();
                while let Some((k, v)) = m.next_entry::<Spanned<String>, Spanned<toml::Value>>()? {
                    pairs.push((k, v));
                }
                Ok(RawTable(pairs))
            }
        }
        d.deserialize_map(Visit)
    }
}

/// Keys are the same when they differ only in `-` against `_`.
pub fn same_key(a: &str, b: &str) -> bool {
    a.len() == b.len() && a.bytes().zip(b.bytes()).all(|(x, y)| norm(x) == norm(y))
}

fn norm(b: u8) -> u8 {
    if b == b'_' {
        b'-'
    } else {
        b
    }
}

/// 1-based line of a byte offset.
fn line_of(text: &str, offset: usize) -> usize {
    text.as_bytes()[..offset.min(text.len())]
        .iter()
        .filter(|&&b| b == b'\n')
        .count()
        + 1
}

impl SweepFile {
    /// Reads (within [`crate::io::input::SWEEP_FILE`]'s size limit) and parses a sweep file.
    pub fn read(path: &Path) -> Result<(SweepFile, String), SweepError> {
        let file = path.display().to_string();
        let text =
            crate::io::input::read_text(path, crate::io::input::SWEEP_FILE).map_err(|e| {
                SweepError::Read {
                    file: file.clone(),
                    message: e.to_string(),
                }
            })?;
        let parsed = SweepFile::parse(&text, &file)?;
        Ok((parsed, text))
    }

    /// Parses sweep-file text; `file` names it in errors.
    pub fn parse(text: &str, file: &str) -> Result<SweepFile, SweepError> {
        let at = |line: usize, key: &str, message: String| SweepError::At {
            file: file.to_string(),
            line,
            key: key.to_string(),
            message,
        };
        let raw: RawFile = toml::from_str(text).map_err(|e| {
            let line = e.span().map_or(1, |s| line_of(text, s.start));
            at(line, "", e.message().to_string())
        })?;
        let line = |s: std::ops::Range<usize>| line_of(text, s.start);
        let name = raw.name.get_ref().trim().to_string();
        if name.is_empty()
            || !name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
        {
            return Err(at(
                line(raw.name.span()),
                "name",
                format!("expected a name of letters, digits, '-', '_' or '.', found {name:?}"),
            ));
        }
        let command = Key {
            name: raw.command.get_ref().clone(),
            line: line(raw.command.span()),
        };

        let key_of = |k: &Spanned<String>| Key {
            name: k.get_ref().clone(),
            line: line(k.span()),
        };
        // A scalar value, or an error naming the key.
        let scalar = |k: &Key, v: &toml::Value| -> Result<SweepValue, SweepError> {
            Ok(match v {
                toml::Value::String(s) => SweepValue::Str(s.clone()),
                toml::Value::Integer(i) => SweepValue::Int(*i),
                toml::Value::Float(x) if x.is_finite() => SweepValue::Float(*x),
                toml::Value::Float(x) => {
                    return Err(at(
                        k.line,
                        &k.name,
                        format!("expected a finite number, found {x}"),
                    ))
                }
                toml::Value::Boolean(b) => SweepValue::Bool(*b),
                other => {
                    return Err(at(
                        k.line,
                        &k.name,
                        format!(
                            "expected a string, number or boolean, found a {}",
                            other.type_str()
                        ),
                    ))
                }
            })
        };
        let settings_of = |table: &RawTable, lists: bool| -> Result<Vec<Setting>, SweepError> {
            let mut out: Vec<Setting> = Vec::new();
            let mut pairs: Vec<_> = table.0.iter().collect();
            pairs.sort_by_key(|(k, _)| k.span().start);
            for (k, v) in pairs {
                let key = key_of(k);
                if let Some(prev) = out.iter().find(|s| same_key(&s.key.name, &key.name)) {
                    return Err(at(
                        key.line,
                        &key.name,
                        format!(
                            "the same key as `{}` on line {}",
                            prev.key.name, prev.key.line
                        ),
                    ));
                }
                let values = match v.get_ref() {
                    toml::Value::Array(items) if lists => items
                        .iter()
                        .map(|x| scalar(&key, x))
                        .collect::<Result<_, _>>()?,
                    toml::Value::Array(_) => {
                        return Err(at(
                            key.line,
                            &key.name,
                            "expected one value here; lists of values belong in [grid]".into(),
                        ))
                    }
                    x => vec![scalar(&key, x)?],
                };
                out.push(Setting { key, values });
            }
            Ok(out)
        };

        // The grid: every key a non-empty list.
        let mut grid: Vec<Setting> = Vec::new();
        if let Some(g) = &raw.grid {
            let mut pairs: Vec<_> = g.get_ref().0.iter().collect();
            pairs.sort_by_key(|(k, _)| k.span().start);
            for (k, v) in pairs {
                let key = key_of(k);
                let toml::Value::Array(items) = v.get_ref() else {
                    return Err(at(
                        key.line,
                        &key.name,
                        format!(
                            "a grid key takes a list of values, found a {} (put a single value in [options])",
                            v.get_ref().type_str()
                        ),
                    ));
                };
                if items.is_empty() {
                    return Err(at(
                        key.line,
                        &key.name,
                        "an empty list gives no cells".into(),
                    ));
                }
                if let Some(prev) = grid.iter().find(|s| same_key(&s.key.name, &key.name)) {
                    return Err(at(
                        key.line,
                        &key.name,
                        format!(
                            "the same key as `{}` on line {}",
                            prev.key.name, prev.key.line
                        ),
                    ));
                }
                let values: Vec<SweepValue> = items
                    .iter()
                    .map(|x| scalar(&key, x))
                    .collect::<Result<_, _>>()?;
                for (i, a) in values.iter().enumerate() {
                    if values[..i].contains(a) {
                        return Err(at(
                            key.line,
                            &key.name,
                            format!("the value {a} is listed twice"),
                        ));
                    }
                }
                grid.push(Setting { key, values });
            }
        }
        let options = match &raw.options {
            Some(o) => settings_of(o.get_ref(), true)?,
            None => Vec::new(),
        };
        for o in &options {
            if let Some(g) = grid.iter().find(|g| same_key(&g.key.name, &o.key.name)) {
                return Err(at(
                    o.key.line,
                    &o.key.name,
                    format!(
                        "also a grid key (line {}): give it in one place",
                        g.key.line
                    ),
                ));
            }
        }

        // The grid's product, last key fastest (as nested loops in the file's order).
        let mut cells: Vec<CellSpec> = Vec::new();
        if !grid.is_empty() {
            let total = grid.iter().try_fold(1usize, |n, s| {
                n.checked_mul(s.values.len()).filter(|&n| n <= MAX_CELLS)
            });
            let Some(total) = total else {
                let k = &grid[0].key;
                return Err(at(
                    k.line,
                    &k.name,
                    format!("the grid has more than {MAX_CELLS} cells"),
                ));
            };
            for mut i in 0..total {
                let mut settings = vec![None; grid.len()];
                for (j, s) in grid.iter().enumerate().rev() {
                    let n = s.values.len();
                    settings[j] = Some(Setting {
                        key: s.key.clone(),
                        values: vec![s.values[i % n].clone()],
                    });
                    i /= n;
                }
                cells.push(CellSpec {
                    settings: settings.into_iter().flatten().collect(),
                    origin: "the grid".into(),
                    identity: grid.len(),
                });
            }
        }
        for (n, c) in raw.cells.iter().enumerate() {
            let settings = settings_of(c.get_ref(), false)?;
            if settings.is_empty() {
                return Err(at(
                    line(c.span()),
                    "cells",
                    format!("[[cells]] entry {} sets no key", n + 1),
                ));
            }
            for s in &settings {
                if let Some(o) = options.iter().find(|o| same_key(&o.key.name, &s.key.name)) {
                    return Err(at(
                        s.key.line,
                        &s.key.name,
                        format!(
                            "also in [options] (line {}): give it in one place",
                            o.key.line
                        ),
                    ));
                }
            }
            // Grid keys first, in the grid's order, so the columns line up.
            let mut ordered: Vec<Setting> = Vec::new();
            for g in &grid {
                if let Some(s) = settings.iter().find(|s| same_key(&s.key.name, &g.key.name)) {
                    ordered.push(s.clone());
                }
            }
            for s in settings {
                if !grid.iter().any(|g| same_key(&g.key.name, &s.key.name)) {
                    ordered.push(s);
                }
            }
            cells.push(CellSpec {
                identity: ordered.len(),
                settings: ordered,
                origin: format!("[[cells]] entry {}", n + 1),
            });
        }
        if cells.is_empty() {
            return Err(at(
                command.line,
                "grid",
                "the file defines no cell: give a [grid] with at least one key, or [[cells]]"
                    .into(),
            ));
        }
        if cells.len() > MAX_CELLS {
            return Err(at(
                command.line,
                "cells",
                format!("the file has {} cells, more than {MAX_CELLS}", cells.len()),
            ));
        }

        // Options, then overrides, in the file's order.
        for c in &mut cells {
            c.settings.extend(options.iter().cloned());
        }
        for (n, o) in raw.overrides.iter().enumerate() {
            let Some((_, when_value)) = o.get_ref().0.iter().find(|(k, _)| k.get_ref() == "when")
            else {
                return Err(at(
                    line(o.span()),
                    "override",
                    format!("[[override]] entry {} has no `when` table", n + 1),
                ));
            };
            let rest = RawTable(
                o.get_ref()
                    .0
                    .iter()
                    .filter(|(k, _)| k.get_ref() != "when")
                    .cloned()
                    .collect(),
            );
            let settings = settings_of(&rest, false)?;
            let toml::Value::Table(conditions) = when_value.get_ref() else {
                return Err(at(
                    line(when_value.span()),
                    "when",
                    "expected a table of key = value conditions".into(),
                ));
            };
            if conditions.is_empty() || settings.is_empty() {
                return Err(at(
                    line(when_value.span()),
                    "when",
                    "an override needs at least one condition and one key to set".into(),
                ));
            }
            let when_line = line(when_value.span());
            let mut matched = 0;
            let conditions: Vec<(Key, SweepValue)> = conditions
                .iter()
                .map(|(k, v)| {
                    let key = Key {
                        name: k.clone(),
                        line: when_line,
                    };
                    let v = scalar(&key, v)?;
                    Ok((key, v))
                })
                .collect::<Result<_, SweepError>>()?;
            for c in &mut cells {
                let hit = conditions.iter().all(|(k, v)| {
                    c.get(&k.name)
                        .is_some_and(|s| s.values.len() == 1 && loose_eq(&s.values[0], v))
                });
                if !hit {
                    continue;
                }
                matched += 1;
                for s in &settings {
                    if grid.iter().any(|g| same_key(&g.key.name, &s.key.name)) {
                        return Err(at(
                            s.key.line,
                            &s.key.name,
                            "an override may not change a grid key (it names the cell)".into(),
                        ));
                    }
                    match c
                        .settings
                        .iter_mut()
                        .find(|x| same_key(&x.key.name, &s.key.name))
                    {
                        Some(x) => *x = s.clone(),
                        None => c.settings.push(s.clone()),
                    }
                }
            }
            if matched == 0 {
                return Err(at(
                    when_line,
                    "when",
                    format!("[[override]] entry {} matches no cell", n + 1),
                ));
            }
        }

        let grid_keys = grid.iter().map(|g| g.key.name.clone()).collect();
        Ok(SweepFile {
            name,
            command,
            description: raw.description,
            grid_keys,
            cells,
        })
    }
}

/// Condition matching: an integer condition matches the same number written as a float.
fn loose_eq(a: &SweepValue, b: &SweepValue) -> bool {
    match (a, b) {
        (SweepValue::Int(i), SweepValue::Float(x)) | (SweepValue::Float(x), SweepValue::Int(i)) => {
            *i as f64 == *x
        }
        _ => a == b,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TABLE1: &str = r#"
name = "table1"
command = "train"
[grid]
bench = ["magnetic-sup", "lin-pendulum", "satellite", "helicopter", "magnetic-ptr", "inver-pendulum", "car-platoon-4", "acc"]
seed = [0, 1, 2]
method = ["marvel", "npg"]
[options]
iters = 3000
"#;

    fn values(c: &CellSpec) -> Vec<String> {
        c.settings
            .iter()
            .map(|s| format!("{}={}", s.key.name, s.values[0]))
            .collect()
    }

    #[test]
    fn the_table1_grid_expands_to_every_combination_last_key_fastest() {
        let f = SweepFile::parse(TABLE1, "t.toml").unwrap();
        assert_eq!(f.cells.len(), 8 * 3 * 2);
        assert_eq!(f.grid_keys, ["bench", "seed", "method"]);
        assert_eq!(
            values(&f.cells[0]),
            [
                "bench=magnetic-sup",
                "seed=0",
                "method=marvel",
                "iters=3000"
            ]
        );
        assert_eq!(
            values(&f.cells[1]),
            ["bench=magnetic-sup", "seed=0", "method=npg", "iters=3000"]
        );
        assert_eq!(
            values(&f.cells[47])[..3],
            ["bench=acc", "seed=2", "method=npg"]
        );
    }

    #[test]
    fn explicit_cells_follow_the_grid_and_overrides_set_keys_on_matching_cells() {
        let text = r#"
name = "s"
command = "train"
[grid]
bench = ["acc", "satellite"]
[options]
iters = 100
[[cells]]
bench = "cartpole"
seed = 4
[[override]]
when = { bench = "acc" }
iters = 7
"#;
        let f = SweepFile::parse(text, "s.toml").unwrap();
        assert_eq!(f.cells.len(), 3);
        assert_eq!(values(&f.cells[0]), ["bench=acc", "iters=7"]);
        assert_eq!(values(&f.cells[1]), ["bench=satellite", "iters=100"]);
        assert_eq!(
            values(&f.cells[2]),
            ["bench=cartpole", "seed=4", "iters=100"]
        );
        assert_eq!(f.cells[2].origin, "[[cells]] entry 1");
    }

    fn err(text: &str) -> String {
        SweepFile::parse(text, "bad.toml").unwrap_err().to_string()
    }

    #[test]
    fn an_empty_grid_list_is_an_error_naming_file_line_and_key() {
        let e = err("name = \"x\"\ncommand = \"train\"\n[grid]\nseed = [0]\nbench = []\n");
        assert!(e.starts_with("bad.toml:5: key `bench`:"), "{e}");
        assert!(e.contains("empty"), "{e}");
    }

    #[test]
    fn a_file_without_cells_is_an_error() {
        let e = err("name = \"x\"\ncommand = \"train\"\n[options]\niters = 3\n");
        assert!(e.contains("defines no cell"), "{e}");
    }

    #[test]
    fn an_unknown_top_level_key_is_an_error_with_its_line() {
        let e = err("name = \"x\"\ncommand = \"train\"\ngird = 3\n");
        assert!(e.starts_with("bad.toml:3"), "{e}");
        assert!(e.contains("gird"), "{e}");
    }

    #[test]
    fn a_scalar_grid_key_and_a_list_option_are_errors() {
        let e = err("name = \"x\"\ncommand = \"train\"\n[grid]\nseed = 3\n");
        assert!(e.starts_with("bad.toml:4: key `seed`"), "{e}");
        let e = err(
            "name = \"x\"\ncommand = \"train\"\n[grid]\nseed = [3]\n[[cells]]\nbench = [\"a\"]\n",
        );
        assert!(e.starts_with("bad.toml:6: key `bench`"), "{e}");
    }

    #[test]
    fn a_key_in_grid_and_options_is_an_error() {
        let e = err("name = \"x\"\ncommand = \"train\"\n[grid]\nseed = [3]\n[options]\nseed = 1\n");
        assert!(e.starts_with("bad.toml:6: key `seed`"), "{e}");
    }

    #[test]
    fn an_override_that_matches_nothing_or_changes_a_grid_key_is_an_error() {
        let base = "name = \"x\"\ncommand = \"train\"\n[grid]\nbench = [\"acc\"]\n[[override]]\n";
        let e = err(&format!("{base}when = {{ bench = \"nope\" }}\niters = 3\n"));
        assert!(e.contains("matches no cell"), "{e}");
        let e = err(&format!(
            "{base}when = {{ bench = \"acc\" }}\nbench = \"b\"\n"
        ));
        assert!(e.contains("may not change a grid key"), "{e}");
    }

    #[test]
    fn a_duplicated_grid_value_is_an_error() {
        let e = err("name = \"x\"\ncommand = \"train\"\n[grid]\nseed = [1, 2, 1]\n");
        assert!(e.contains("listed twice"), "{e}");
    }

    #[test]
    fn a_grid_past_the_cell_limit_is_refused_without_expanding_it() {
        let list: Vec<String> = (0..1000).map(|i| i.to_string()).collect();
        let list = list.join(",");
        let text =
            format!("name = \"x\"\ncommand = \"train\"\n[grid]\na = [{list}]\nb = [{list}]\n");
        assert!(err(&text).contains("more than 100000 cells"));
    }

    #[test]
    fn floats_are_written_in_a_form_that_reads_back_exactly() {
        let x = 0.1 + 0.2;
        let s = SweepValue::Float(x).to_string();
        assert_eq!(s.parse::<f64>().unwrap(), x);
        assert_eq!(SweepValue::Float(3.0).to_string(), "3.0");
    }

    #[test]
    fn dash_and_underscore_spell_the_same_key() {
        assert!(same_key("learning-rate", "learning_rate"));
        assert!(!same_key("learning-rate", "learning-rates"));
    }
}
