//! Collecting a sweep: `results.csv` (one row per cell: the naming columns as in the sweep file,
//! then the cell's state and its summary), `results.md` (a summary over seeds beside the paper's
//! numbers, then every cell) and `plots/` (per benchmark: every seed and setting on one figure).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde_json::Value;

use crate::benchmark::paper;
use crate::learn::run_dir::{write_atomic, RunDir};
use crate::verify::scope::Scope;

use super::file::same_key;
use super::manifest::{Manifest, OutputKind};
use super::runner::{cell_state, CellState};
use super::SweepError;

/// One collected row.
#[derive(Debug, Clone)]
pub struct Row {
    pub index: usize,
    pub name: String,
    pub columns: Vec<(String, String)>,
    pub state: CellState,
    /// Summary fields, flattened (`a.b` for nested objects).
    pub fields: BTreeMap<String, Value>,
    /// The verdict's scope in brief (see [`Scope::brief`]), when the summary states one.
    pub scope: Option<String>,
}

impl Row {
    fn column(&self, key: &str) -> Option<&str> {
        self.columns
            .iter()
            .find(|(k, _)| same_key(k, key))
            .map(|(_, v)| v.as_str())
    }

    fn number(&self, key: &str) -> Option<f64> {
        self.fields.get(key).and_then(Value::as_f64)
    }

    fn flag(&self, key: &str) -> Option<bool> {
        self.fields.get(key).and_then(Value::as_bool)
    }
}

/// What `collect` wrote.
#[derive(Debug, Clone)]
pub struct Collected {
    pub rows: Vec<Row>,
    pub csv: PathBuf,
    pub markdown: PathBuf,
    pub plots: Vec<PathBuf>,
}

fn flatten(prefix: &str, v: &Value, out: &mut BTreeMap<String, Value>, order: &mut Vec<String>) {
    match v {
        Value::Object(map) => {
            for (k, x) in map {
                let key = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                flatten(&key, x, out, order);
            }
        }
        other => {
            // Each key once in the column order, whichever cell brought it first.
            if !order.iter().any(|k| k == prefix) {
                order.push(prefix.to_string());
            }
            out.insert(prefix.to_string(), other.clone());
        }
    }
}

/// Reads every cell's state and summary.
pub fn rows(dir: &Path) -> Result<(Manifest, Vec<Row>, Vec<String>), SweepError> {
    let m = Manifest::read(dir)?;
    let mut order: Vec<String> = Vec::new();
    let mut rows = Vec::with_capacity(m.cells.len());
    for cell in &m.cells {
        let (state, status, _) = cell_state(&m, dir, cell)?;
        let mut fields = BTreeMap::new();
        let summary = match m.output_kind {
            OutputKind::RunDir if state == CellState::Done => {
                // Either route's summary, of the one format or converted from a per-route one.
                Some(RunDir::new(&m.output(dir, cell)).summary_json()?)
            }
            _ => status.as_ref().and_then(|s| s.summary.clone()),
        };
        if let Some(s) = &summary {
            flatten("", s, &mut fields, &mut order);
        }
        let scope = summary
            .as_ref()
            .and_then(|s| s.get("scope"))
            .and_then(|v| serde_json::from_value::<Scope>(v.clone()).ok())
            .map(|s| s.brief());
        if let Some(s) = &status {
            if let Some(secs) = s.seconds {
                fields.insert("wall_seconds".into(), Value::from(secs));
            }
            if let Some(e) = &s.error {
                fields.insert("error".into(), Value::String(e.clone()));
            }
        }
        rows.push(Row {
            index: cell.index,
            name: cell.name.clone(),
            columns: m
                .columns
                .iter()
                .map(|k| {
                    let v = cell
                        .columns
                        .iter()
                        .find(|(c, _)| same_key(c, k))
                        .map(|(_, v)| v.to_string())
                        .unwrap_or_default();
                    (k.clone(), v)
                })
                .collect(),
            state,
            fields,
            scope,
        });
    }
    // Summary fields that repeat a naming column are left to the column.
    order.retain(|k| !m.columns.iter().any(|c| same_key(c, k)));
    for extra in ["wall_seconds", "error"] {
        if rows.iter().any(|r| r.fields.contains_key(extra)) && !order.iter().any(|k| k == extra) {
            order.push(extra.into());
        }
    }
    Ok((m, rows, order))
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

fn text(v: Option<&Value>) -> String {
    match v {
        None | Some(Value::Null) => String::new(),
        Some(Value::String(s)) => s.clone(),
        Some(other) => other.to_string(),
    }
}

/// Writes `results.csv`, `results.md` and `plots/` into `dir`.
pub fn collect(dir: &Path) -> Result<Collected, SweepError> {
    let (m, rows, fields) = rows(dir)?;
    let mut csv = String::new();
    let mut header: Vec<String> = m.columns.clone();
    header.push("cell".into());
    header.push("state".into());
    header.extend(fields.iter().cloned());
    csv.push_str(
        &header
            .iter()
            .map(|h| csv_field(h))
            .collect::<Vec<_>>()
            .join(","),
    );
    csv.push('\n');
    for r in &rows {
        let mut line: Vec<String> = r.columns.iter().map(|(_, v)| csv_field(v)).collect();
        line.push(csv_field(&r.name));
        line.push(r.state.name().into());
        line.extend(fields.iter().map(|k| csv_field(&text(r.fields.get(k)))));
        csv.push_str(&line.join(","));
        csv.push('\n');
    }
    let csv_path = dir.join("results.csv");
    write_atomic(&csv_path, csv.as_bytes())
        .map_err(|e| SweepError::dir(&csv_path, e.to_string()))?;

    let md = markdown(&m, &rows, &fields);
    let md_path = dir.join("results.md");
    write_atomic(&md_path, md.as_bytes()).map_err(|e| SweepError::dir(&md_path, e.to_string()))?;

    let plots = if m.output_kind == OutputKind::RunDir {
        plot_runs(dir, &m, &rows)?
    } else {
        Vec::new()
    };
    Ok(Collected {
        rows,
        csv: csv_path,
        markdown: md_path,
        plots,
    })
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    v.retain(|x| x.is_finite());
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    })
}

fn fmt_num(x: Option<f64>) -> String {
    match x {
        None => "–".into(),
        // A summary stores an unbounded loss as the largest f64 (JSON has no infinity).
        Some(x) if x >= f64::MAX => "∞".into(),
        Some(x) if x == x.round() && x.abs() < 1e9 => format!("{x:.0}"),
        Some(x) if x.abs() >= 1e6 => format!("{x:.3e}"),
        Some(x) if x.abs() >= 100.0 => format!("{x:.1}"),
        Some(x) => format!("{x:.3}"),
    }
}

fn markdown(m: &Manifest, rows: &[Row], fields: &[String]) -> String {
    let mut md = String::new();
    let _ = writeln!(md, "# Sweep `{}`: `marvel {}`\n", m.name, m.command);
    if let Some(d) = &m.description {
        let _ = writeln!(md, "{d}\n");
    }
    let count = |s: CellState| rows.iter().filter(|r| r.state == s).count();
    let _ = writeln!(
        md,
        "Planned from `{}`: {} cells; {} done, {} failed, {} interrupted, {} running, {} pending.\n",
        m.source,
        rows.len(),
        count(CellState::Done),
        count(CellState::Failed),
        count(CellState::Interrupted),
        count(CellState::Running),
        count(CellState::Pending)
    );

    // Groups: every naming column but the seed.
    let group_keys: Vec<&String> = m.columns.iter().filter(|k| !same_key(k, "seed")).collect();
    if m.columns.iter().any(|k| same_key(k, "seed")) && !group_keys.is_empty() {
        let mut groups: Vec<(Vec<String>, Vec<&Row>)> = Vec::new();
        for r in rows {
            let key: Vec<String> = group_keys
                .iter()
                .map(|k| r.column(k).unwrap_or("").to_string())
                .collect();
            match groups.iter_mut().find(|(k, _)| *k == key) {
                Some((_, members)) => members.push(r),
                None => groups.push((key, vec![r])),
            }
        }
        let _ = writeln!(md, "## Over seeds\n");
        if m.command == "train" {
            summary_train(&mut md, &group_keys, &groups);
        } else {
            summary_generic(&mut md, &group_keys, &groups, fields);
        }
    }

    let _ = writeln!(md, "## Every cell\n");
    let shown: Vec<&String> = fields
        .iter()
        .filter(|f| {
            !matches!(
                f.as_str(),
                "benchmark" | "method" | "semantics" | "safe_iterations" | "scope"
            ) && !f.starts_with("scope.")
                && rows
                    .iter()
                    .any(|r| r.fields.get(*f).is_some_and(|v| !v.is_null()))
        })
        .take(12)
        .collect();
    let with_scope = rows.iter().any(|r| r.scope.is_some());
    let mut header: Vec<String> = m.columns.clone();
    header.push("state".into());
    header.extend(shown.iter().map(|s| s.to_string()));
    if with_scope {
        header.push("scope".into());
    }
    let _ = writeln!(md, "| {} |", header.join(" | "));
    let _ = writeln!(md, "|{}", "---|".repeat(header.len()));
    for r in rows {
        let mut cells: Vec<String> = r.columns.iter().map(|(_, v)| v.clone()).collect();
        cells.push(r.state.name().into());
        for f in &shown {
            let v = r.fields.get(*f);
            cells.push(match v {
                Some(Value::Number(n)) => fmt_num(n.as_f64()),
                other => text(other).replace('|', "\\|"),
            });
        }
        if with_scope {
            cells.push(r.scope.clone().unwrap_or_else(|| "–".into()));
        }
        let _ = writeln!(md, "| {} |", cells.join(" | "));
    }
    md
}

/// The first iteration at zero loss of an unknown-dynamics run (its summary's
/// `model.first_safe`; `first_safe` in summaries written before the model part was nested).
fn first_zero(r: &Row) -> Option<f64> {
    r.number("model.first_safe")
        .or_else(|| r.number("first_safe"))
}

fn summary_train(md: &mut String, keys: &[&String], groups: &[(Vec<String>, Vec<&Row>)]) {
    let bench_at = keys.iter().position(|k| same_key(k, "bench"));
    let mut header: Vec<String> = keys.iter().map(|k| k.to_string()).collect();
    header.extend(
        [
            "verified",
            "median iterations",
            "median seconds",
            "max K",
            "max parts",
            "median best loss",
            "paper iterations",
            "paper K",
            "paper baseline loss",
        ]
        .map(String::from),
    );
    let _ = writeln!(md, "| {} |", header.join(" | "));
    let _ = writeln!(md, "|{}", "---|".repeat(header.len()));
    for (key, members) in groups {
        let done: Vec<&&Row> = members
            .iter()
            .filter(|r| r.state == CellState::Done)
            .collect();
        let verified: Vec<&&Row> = done
            .iter()
            .copied()
            .filter(|r| r.flag("verified") == Some(true) || first_zero(r).is_some())
            .collect();
        // A known-dynamics run stops when verified, so its iterations are the count to verified;
        // an unknown-dynamics run may keep going after its first zero loss (`--keep-going`).
        let iterations = |r: &Row| first_zero(r).or_else(|| r.number("iterations"));
        let med_iter = median(verified.iter().filter_map(|r| iterations(r)).collect());
        let med_secs = median(
            verified
                .iter()
                .filter_map(|r| r.number("seconds"))
                .collect(),
        );
        let max_k = verified
            .iter()
            .filter_map(|r| r.number("k").or_else(|| r.number("scope.time.k")))
            .fold(None, |a: Option<f64>, x| Some(a.map_or(x, |a| a.max(x))));
        let max_parts = verified
            .iter()
            .filter_map(|r| r.number("parts"))
            .fold(None, |a: Option<f64>, x| Some(a.map_or(x, |a| a.max(x))));
        let best = median(
            done.iter()
                .filter_map(|r| r.number("best_abstract_loss"))
                .collect(),
        );
        let row = bench_at.and_then(|i| paper::table1_row(&key[i]));
        let mut cells = key.clone();
        cells.push(format!("{}/{}", verified.len(), members.len()));
        cells.push(fmt_num(med_iter));
        cells.push(fmt_num(med_secs));
        cells.push(fmt_num(max_k));
        cells.push(fmt_num(max_parts));
        cells.push(fmt_num(best));
        cells.push(row.map_or("–".into(), |p| p.iters.to_string()));
        cells.push(row.and_then(|p| p.k).map_or("–".into(), |k| k.to_string()));
        cells.push(
            row.and_then(|p| p.abs_loss)
                .map_or("–".into(), |l| l.to_string()),
        );
        let _ = writeln!(md, "| {} |", cells.join(" | "));
    }
    let _ = writeln!(
        md,
        "\n\"verified\" counts cells whose policy was verified (zero abstract loss, for unknown dynamics with respect to the learned model); medians are over those cells. The paper's numbers are its Table 1 (ACC: Sec. 5.1; CartPole: Sec. 2); its baseline loss is the best abstract safety loss NPG reached, to compare with our NPG rows' median best loss.\n"
    );
}

/// The columns of an accuracy summary over seeds, in order: the share of states outside (the
/// paper's Sec. 5.2 measure) with its 95 % Clopper–Pearson interval, then the counts behind it,
/// then how tight the boxes are (box width over the real spread: median and 90th percentile).
const ACCURACY_COLUMNS: &[&str] = &[
    "percent_outside",
    "percent_outside_ci_low",
    "percent_outside_ci_high",
    "states",
    "states_outside",
    "model_horizon",
    "percent_coordinates_outside",
    "tightness.median",
    "tightness.p90",
];

fn summary_generic(
    md: &mut String,
    keys: &[&String],
    groups: &[(Vec<String>, Vec<&Row>)],
    fields: &[String],
) {
    let is_numeric = |f: &String| {
        groups
            .iter()
            .flat_map(|(_, m)| m.iter())
            .any(|r| r.fields.get(f).is_some_and(Value::is_number))
    };
    // An accuracy summary leads with the paper's measure (the share of states with any
    // coordinate outside its box) and its interval, with the paper's figure beside it; the
    // per-coordinate share is a different, smaller number and must not stand next to it.
    let accuracy = fields.iter().any(|f| f == "percent_outside");
    let numeric: Vec<&String> = if accuracy {
        ACCURACY_COLUMNS
            .iter()
            .filter_map(|c| fields.iter().find(|f| f.as_str() == *c))
            .filter(|f| is_numeric(f))
            .collect()
    } else {
        fields.iter().filter(|f| is_numeric(f)).take(8).collect()
    };
    let bench_at = keys.iter().position(|k| same_key(k, "bench"));
    let mut header: Vec<String> = keys.iter().map(|k| k.to_string()).collect();
    header.push("done".into());
    header.extend(numeric.iter().map(|f| format!("median {f}")));
    // The paper's figure stands right after the measure it is compared with.
    let paper_at = keys.len() + 2;
    if accuracy {
        header.insert(paper_at.min(header.len()), "paper % outside".into());
    }
    let _ = writeln!(md, "| {} |", header.join(" | "));
    let _ = writeln!(md, "|{}", "---|".repeat(header.len()));
    for (key, members) in groups {
        let done: Vec<&&Row> = members
            .iter()
            .filter(|r| r.state == CellState::Done)
            .collect();
        let mut cells = key.clone();
        cells.push(format!("{}/{}", done.len(), members.len()));
        for f in &numeric {
            cells.push(fmt_num(median(
                done.iter().filter_map(|r| r.number(f)).collect(),
            )));
        }
        if accuracy {
            let paper = bench_at.and_then(|i| paper::inaccuracy_percent(&key[i]));
            cells.insert(
                paper_at.min(cells.len()),
                paper.map_or("–".into(), |p| format!("{p}")),
            );
        }
        let _ = writeln!(md, "| {} |", cells.join(" | "));
    }
    md.push('\n');
}

/// A numeric column of a cell's `progress.csv`, by header name.
fn progress_series(run: &Path, column: &str) -> Option<Vec<(f64, f64)>> {
    let text = std::fs::read_to_string(run.join("progress.csv")).ok()?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next()?.split(',').collect();
    let at = header.iter().position(|h| *h == column)?;
    let x_at = header.iter().position(|h| *h == "iteration")?;
    Some(
        lines
            .filter_map(|l| {
                let f: Vec<&str> = l.split(',').collect();
                let x = f.get(x_at)?.parse::<f64>().ok()?;
                let y = match *f.get(at)? {
                    "inf" => f64::INFINITY,
                    s => s.parse::<f64>().ok()?,
                };
                Some((x, y))
            })
            .collect(),
    )
}

fn plot_runs(dir: &Path, m: &Manifest, rows: &[Row]) -> Result<Vec<PathBuf>, SweepError> {
    let plots = dir.join("plots");
    std::fs::create_dir_all(&plots).map_err(|e| SweepError::dir(&plots, e.to_string()))?;
    let mut benches: Vec<String> = Vec::new();
    for r in rows {
        let b = r.column("bench").unwrap_or("all").to_string();
        if !benches.contains(&b) {
            benches.push(b);
        }
    }
    let mut written = Vec::new();
    for bench in benches {
        let members: Vec<&Row> = rows
            .iter()
            .filter(|r| r.column("bench").unwrap_or("all") == bench)
            .collect();
        let mut loss: Vec<(String, Vec<(f64, f64)>)> = Vec::new();
        let mut reward: Vec<(String, Vec<(f64, f64)>)> = Vec::new();
        for r in &members {
            let run = dir.join(&m.cells[r.index].output);
            let label: Vec<String> = r
                .columns
                .iter()
                .filter(|(k, _)| !same_key(k, "bench"))
                .map(|(k, v)| {
                    if same_key(k, "seed") {
                        format!("s{v}")
                    } else {
                        v.clone()
                    }
                })
                .collect();
            let label = if label.is_empty() {
                r.name.clone()
            } else {
                label.join(" ")
            };
            if let Some(s) = progress_series(&run, "abstract_loss") {
                loss.push((label.clone(), s));
            }
            if let Some(s) = progress_series(&run, "reward") {
                reward.push((label, s));
            }
        }
        let safe_name: String = bench
            .chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                    c
                } else {
                    '_'
                }
            })
            .collect();
        type Draw = fn(&Path, &str, &[(&str, &[(f64, f64)])]) -> anyhow::Result<()>;
        let losses: Draw = crate::learn::plot::plot_losses;
        let rewards: Draw = |path, title, series| {
            crate::learn::plot::plot_values(path, title, "mean reward", series)
        };
        for (what, title, curves, draw) in [
            ("loss", "abstract safety loss", &loss, losses),
            ("reward", "reward", &reward, rewards),
        ] {
            if curves.is_empty() {
                continue;
            }
            let path = plots.join(format!("{safe_name}-{what}.png"));
            let series: Vec<(&str, &[(f64, f64)])> = curves
                .iter()
                .map(|(n, s)| (n.as_str(), s.as_slice()))
                .collect();
            draw(&path, &format!("{bench}: {title}"), &series)
                .map_err(|e| SweepError::dir(&path, e.to_string()))?;
            written.push(path);
        }
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_fields_with_commas_and_quotes_are_quoted() {
        assert_eq!(csv_field("a,b"), "\"a,b\"");
        assert_eq!(csv_field("say \"x\""), "\"say \"\"x\"\"\"");
        assert_eq!(csv_field("plain"), "plain");
    }

    #[test]
    fn an_accuracy_summary_puts_the_papers_share_of_states_beside_ours_not_the_coordinate_share() {
        let mut fields = BTreeMap::new();
        // Alphabetical order puts the per-coordinate share first, as the flattened summary does.
        for (k, v) in [
            ("coordinate_samples", 441232.0),
            ("percent_coordinates_outside", 0.024),
            ("percent_outside", 0.249),
            ("percent_outside_ci_high", 0.303),
            ("percent_outside_ci_low", 0.203),
            ("states", 40112.0),
            ("states_outside", 100.0),
        ] {
            fields.insert(k.to_string(), serde_json::json!(v));
        }
        let row = Row {
            index: 0,
            name: "0000-hopper-0".into(),
            columns: vec![("bench".into(), "hopper".into())],
            state: CellState::Done,
            fields: fields.clone(),
            scope: None,
        };
        let bench = "bench".to_string();
        let names: Vec<String> = fields.keys().cloned().collect();
        let mut md = String::new();
        summary_generic(
            &mut md,
            &[&bench],
            &[(vec!["hopper".into()], vec![&row])],
            &names,
        );
        let mut lines = md.lines();
        let header = lines.next().unwrap();
        assert!(
            header.starts_with(
                "| bench | done | median percent_outside | paper % outside | median percent_outside_ci_low | median percent_outside_ci_high |"
            ),
            "{header}"
        );
        let hopper = lines.nth(1).unwrap();
        assert!(
            hopper.starts_with("| hopper | 1/1 | 0.249 | 0.37 | 0.203 | 0.303 |"),
            "{hopper}"
        );
    }

    #[test]
    fn an_unknown_dynamics_row_counts_iterations_to_its_first_zero_loss_not_its_budget() {
        let cell = |seed: &str, first_safe: f64| Row {
            index: 0,
            name: format!("cartpole-unknown-{seed}"),
            columns: vec![
                ("bench".into(), "cartpole-unknown".into()),
                ("seed".into(), seed.into()),
            ],
            state: CellState::Done,
            fields: [
                ("iterations", serde_json::json!(65)),
                ("verified", serde_json::json!(true)),
                ("model.first_safe", serde_json::json!(first_safe)),
                ("scope.time.k", serde_json::json!(195)),
            ]
            .into_iter()
            .map(|(k, v)| (k.to_string(), v))
            .collect(),
            scope: None,
        };
        let (a, b, c) = (cell("0", 10.0), cell("1", 8.0), cell("2", 11.0));
        let bench = "bench".to_string();
        let mut md = String::new();
        summary_train(
            &mut md,
            &[&bench],
            &[(vec!["cartpole-unknown".into()], vec![&a, &b, &c])],
        );
        let line = md
            .lines()
            .find(|l| l.starts_with("| cartpole-unknown |"))
            .unwrap();
        assert!(
            line.starts_with("| cartpole-unknown | 3/3 | 10 | – | 195 |"),
            "{line}"
        );
    }

    #[test]
    fn the_median_skips_non_finite_values() {
        assert_eq!(median(vec![3.0, f64::NAN, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(vec![4.0, 1.0]), Some(2.5));
        assert_eq!(median(vec![]), None);
    }

    #[test]
    fn nested_summaries_flatten_to_dotted_keys() {
        let v: Value = serde_json::json!({"a": 1, "b": {"c": 2, "d": {"e": 3}}});
        let mut out = BTreeMap::new();
        let mut order = Vec::new();
        flatten("", &v, &mut out, &mut order);
        assert_eq!(order, ["a", "b.c", "b.d.e"]);
        assert_eq!(out["b.c"], Value::from(2));
        assert_eq!(out["b.d.e"], Value::from(3));
    }

    #[test]
    fn a_key_that_many_summaries_share_is_one_column() {
        let mut order = Vec::new();
        for k in [1, 2, 3] {
            let v: Value = serde_json::json!({"scope": {"time": {"kind": "inductive", "k": k}}});
            flatten("", &v, &mut BTreeMap::new(), &mut order);
        }
        assert_eq!(order, ["scope.time.k", "scope.time.kind"]);
    }

    #[test]
    fn an_unbounded_loss_reads_as_infinity_and_large_values_in_scientific_notation() {
        assert_eq!(fmt_num(Some(f64::MAX)), "∞");
        assert_eq!(fmt_num(Some(1052308.9)), "1.052e6");
        assert_eq!(fmt_num(Some(2_200_000.0)), "2200000");
        assert_eq!(fmt_num(Some(0.25)), "0.250");
    }
}
