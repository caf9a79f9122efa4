//! Planning: a sweep file checked against its command and written as `DIR/manifest.json`, one
//! entry per cell with the exact command line that runs it.
//!
//! Every key of every cell is checked by the command's own argument parser (clap's definition of
//! the subcommand, handed in as a [`CommandSpec`]) and then by the command's own checks of the
//! values, so a sweep accepts exactly what the command line accepts and refuses it with the same
//! words, plus the file, line and key.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::learn::run_dir::write_atomic;

use super::file::{same_key, CellSpec, Setting, SweepFile, SweepValue};
use super::SweepError;

/// The manifest's format.
pub const MANIFEST_FORMAT: &str = "marvel-sweep-manifest/1";

/// Keys the runner sets itself.
const RESERVED: &[(&str, &str)] = &[
    ("out", "the runner places each cell's output under DIR/runs"),
    ("resume", "the runner resumes interrupted cells itself"),
    ("threads", "give `marvel sweep run --threads K`"),
    ("json", "the runner asks for the JSON summary itself"),
    ("quiet", "the runner hides progress bars itself"),
];

/// What a cell's command writes, and so how the runner points it at its output.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OutputKind {
    /// A run directory the command creates (`--out DIR`) and continues (`--resume DIR`).
    RunDir,
    /// One file inside the cell's directory (`--out CELL/NAME`); the command prints its summary
    /// as one JSON object (`--json`).
    File,
}

/// A command a sweep can run: its name, clap's definition of its arguments, where its output
/// goes, and the command's own check of parsed arguments.
pub struct CommandSpec {
    pub name: &'static str,
    pub clap: clap::Command,
    pub output: OutputKind,
    /// For [`OutputKind::File`], the output file's name inside the cell's directory.
    pub file_name: &'static str,
    /// The command's checks beyond clap's (numbers in range, benchmark names that resolve, …).
    pub check: fn(&clap::ArgMatches) -> Result<(), String>,
}

impl CommandSpec {
    fn has(&self, id: &str) -> bool {
        self.clap.get_arguments().any(|a| a.get_id() == id)
    }

    /// The arguments the runner adds to a cell's command line, for a cell whose output lives at
    /// `output` (absolute or relative to the working directory).
    pub fn runner_args(&self, output: &Path, threads: Option<usize>) -> Vec<String> {
        let mut args = vec![format!("--out={}", output.display())];
        if self.has("quiet") {
            args.push("--quiet".into());
        }
        if self.has("json") {
            args.push("--json".into());
        }
        if let (Some(k), true) = (threads, self.has("threads")) {
            args.push(format!("--threads={k}"));
        }
        args
    }
}

/// One cell of a manifest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Cell {
    pub index: usize,
    /// Unique within the sweep; the name of its output, status and log files.
    pub name: String,
    /// The values that name the cell (grid keys, or the keys of its `[[cells]]` entry).
    pub columns: Vec<(String, SweepValue)>,
    /// Every key the cell sets (columns, options, overrides), as in the file.
    pub settings: Vec<(String, Vec<SweepValue>)>,
    /// The command line without the runner's own arguments: `[command, args…]`.
    pub argv: Vec<String>,
    /// The cell's output, relative to the sweep directory.
    pub output: String,
}

/// `DIR/manifest.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub format: String,
    pub name: String,
    pub command: String,
    pub output_kind: OutputKind,
    pub description: Option<String>,
    /// The sweep file as it was given to `plan`, and the SHA-256 of its bytes.
    pub source: String,
    pub source_sha256: String,
    pub marvel_version: String,
    /// The columns of `results.csv` before the summary: the grid keys, then keys of explicit
    /// cells.
    pub columns: Vec<String>,
    pub cells: Vec<Cell>,
}

impl Manifest {
    pub fn path(dir: &Path) -> PathBuf {
        dir.join("manifest.json")
    }

    /// Reads `DIR/manifest.json`.
    pub fn read(dir: &Path) -> Result<Manifest, SweepError> {
        let path = Manifest::path(dir);
        let text = std::fs::read_to_string(&path).map_err(|e| {
            if e.kind() == std::io::ErrorKind::NotFound {
                SweepError::dir(
                    dir,
                    "not a sweep directory (no manifest.json); plan one with `marvel sweep plan FILE --out DIR`",
                )
            } else {
                SweepError::dir(&path, e.to_string())
            }
        })?;
        let m: Manifest = serde_json::from_str(&text).map_err(|e| SweepError::At {
            file: path.display().to_string(),
            line: e.line(),
            key: String::new(),
            message: format!("corrupt manifest: {e}"),
        })?;
        if m.format != MANIFEST_FORMAT {
            return Err(SweepError::dir(
                &path,
                format!("format {:?}, expected {MANIFEST_FORMAT:?}", m.format),
            ));
        }
        Ok(m)
    }

    /// The cell's output path inside `dir`.
    pub fn output(&self, dir: &Path, cell: &Cell) -> PathBuf {
        dir.join(&cell.output)
    }
}

/// What `plan` did.
#[derive(Debug, Clone, PartialEq)]
pub enum PlanOutcome {
    Created,
    /// The same file was planned into this directory before: nothing changed.
    Unchanged,
    /// A changed file, planned with `force`: the outputs of cells whose command line changed were
    /// moved aside (old path, new path); nothing was deleted.
    Replanned {
        moved: Vec<(PathBuf, PathBuf)>,
    },
}

/// Plans `file` into `dir`: checks every cell against its command (looked up by `commands`) and
/// writes `dir/manifest.json` and `dir/sweep.toml`.
pub fn plan(
    file: &Path,
    dir: &Path,
    force: bool,
    commands: &dyn Fn(&str) -> Option<CommandSpec>,
    command_names: &[&str],
) -> Result<(Manifest, PlanOutcome), SweepError> {
    let (sweep, text) = SweepFile::read(file)?;
    let file_name = file.display().to_string();
    let spec = commands(&sweep.command.name).ok_or_else(|| SweepError::At {
        file: file_name.clone(),
        line: sweep.command.line,
        key: "command".into(),
        message: format!(
            "`{}` is not a command a sweep runs; expected one of {}",
            sweep.command.name,
            command_names.join(", ")
        ),
    })?;
    let sha = hex(&Sha256::digest(text.as_bytes()));
    let manifest = build(&sweep, &spec, &file_name, &sha, dir)?;

    if dir.exists() && !dir.is_dir() {
        return Err(SweepError::dir(dir, "exists and is not a directory"));
    }
    let manifest_path = Manifest::path(dir);
    let mut moved = Vec::new();
    let outcome = if manifest_path.exists() {
        let old = Manifest::read(dir)?;
        if old.source_sha256 == sha && old.cells == manifest.cells {
            return Ok((old, PlanOutcome::Unchanged));
        }
        if !force {
            return Err(SweepError::dir(
                dir,
                format!(
                    "already planned from a different sweep file ({}, {} cells); give --force to replan it (outputs of cells whose command line changed are moved aside, not deleted), or plan into a new directory",
                    old.source,
                    old.cells.len()
                ),
            ));
        }
        let stamp = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs());
        for cell in &old.cells {
            let same = manifest.cells.iter().find(|c| c.name == cell.name);
            if same.is_some_and(|c| c.argv == cell.argv) {
                continue;
            }
            for path in [
                old.output(dir, cell),
                super::runner::status_path(dir, &cell.name),
            ] {
                // The cell's directory for file outputs, the run directory itself otherwise.
                let path =
                    if old.output_kind == OutputKind::File && path.starts_with(dir.join("runs")) {
                        path.parent().map(Path::to_path_buf).unwrap_or(path)
                    } else {
                        path
                    };
                if path.exists() {
                    let mut aside = path.clone().into_os_string();
                    aside.push(format!(".replaced-{stamp}"));
                    let aside = PathBuf::from(aside);
                    std::fs::rename(&path, &aside)
                        .map_err(|e| SweepError::dir(&path, format!("cannot move aside: {e}")))?;
                    moved.push((path, aside));
                }
            }
        }
        PlanOutcome::Replanned {
            moved: moved.clone(),
        }
    } else {
        // A directory may hold other files (a README beside committed results), but not a
        // sweep's own outputs without the manifest that says what they are.
        for own in ["runs", "status", "logs", "results.csv", "sweep.toml"] {
            if dir.join(own).exists() {
                return Err(SweepError::dir(
                    dir,
                    format!("holds `{own}` but no manifest.json: plan into a new directory, or one without a sweep's outputs"),
                ));
            }
        }
        PlanOutcome::Created
    };
    for sub in ["runs", "status", "logs"] {
        std::fs::create_dir_all(dir.join(sub))
            .map_err(|e| SweepError::dir(&dir.join(sub), e.to_string()))?;
    }
    let json = serde_json::to_string_pretty(&manifest)
        .map_err(|e| SweepError::dir(&manifest_path, e.to_string()))?;
    write_atomic(&dir.join("sweep.toml"), text.as_bytes())
        .map_err(|e| SweepError::dir(dir, e.to_string()))?;
    write_atomic(&manifest_path, json.as_bytes())
        .map_err(|e| SweepError::dir(dir, e.to_string()))?;
    Ok((manifest, outcome))
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// The manifest of a parsed sweep file, every cell checked.
fn build(
    sweep: &SweepFile,
    spec: &CommandSpec,
    file: &str,
    sha: &str,
    dir: &Path,
) -> Result<Manifest, SweepError> {
    let mut columns: Vec<String> = sweep.grid_keys.clone();
    for c in &sweep.cells {
        for s in &c.settings[..c.identity] {
            if !columns.iter().any(|k| same_key(k, &s.key.name)) {
                columns.push(s.key.name.clone());
            }
        }
    }
    let width = (sweep.cells.len().max(1) - 1).to_string().len().max(4);
    let mut cells = Vec::with_capacity(sweep.cells.len());
    for (index, c) in sweep.cells.iter().enumerate() {
        let argv = cell_argv(spec, c, file)?;
        let name = cell_name(index, width, c);
        let output = match spec.output {
            OutputKind::RunDir => format!("runs/{name}"),
            OutputKind::File => format!("runs/{name}/{}", spec.file_name),
        };
        // The runner's own arguments take part in the check, so conflicts with them show now.
        let full = with_runner_args(&argv, spec.runner_args(&dir.join(&output), Some(1)));
        check_with_clap(spec, c, &full, file, sweep.command.line)?;
        cells.push(Cell {
            index,
            name,
            columns: c.settings[..c.identity]
                .iter()
                .map(|s| (s.key.name.clone(), s.values[0].clone()))
                .collect(),
            settings: c
                .settings
                .iter()
                .map(|s| (s.key.name.clone(), s.values.clone()))
                .collect(),
            argv,
            output,
        });
    }
    Ok(Manifest {
        format: MANIFEST_FORMAT.into(),
        name: sweep.name.clone(),
        command: spec.name.into(),
        output_kind: spec.output,
        description: sweep.description.clone(),
        source: file.into(),
        source_sha256: sha.into(),
        marvel_version: env!("CARGO_PKG_VERSION").into(),
        columns,
        cells,
    })
}

/// `0007-acc-1-npg`: the index, then the naming values, each cut to 40 safe characters.
fn cell_name(index: usize, width: usize, c: &CellSpec) -> String {
    let mut name = format!("{index:0width$}");
    for s in &c.settings[..c.identity] {
        let v: String = s.values[0]
            .to_string()
            .chars()
            .map(|ch| {
                if ch.is_ascii_alphanumeric() || matches!(ch, '.' | '_' | '-') {
                    ch
                } else {
                    '_'
                }
            })
            .take(40)
            .collect();
        name.push('-');
        name.push_str(v.trim_start_matches('.'));
    }
    name
}

/// The command line of one cell: `[command, --flag=value…, --, positional…]`.
fn cell_argv(spec: &CommandSpec, c: &CellSpec, file: &str) -> Result<Vec<String>, SweepError> {
    let at = |s: &Setting, message: String| SweepError::At {
        file: file.to_string(),
        line: s.key.line,
        key: s.key.name.clone(),
        message,
    };
    let mut flags = Vec::new();
    let mut positional: Vec<(usize, String)> = Vec::new();
    for s in &c.settings {
        if let Some((_, why)) = RESERVED.iter().find(|(k, _)| same_key(k, &s.key.name)) {
            return Err(at(s, format!("is set by the sweep runner ({why})")));
        }
        let arg = spec.clap.get_arguments().find(|a| {
            same_key(a.get_id().as_str(), &s.key.name)
                || a.get_long().is_some_and(|l| same_key(l, &s.key.name))
        });
        let Some(arg) = arg else {
            let known: Vec<String> = spec
                .clap
                .get_arguments()
                .filter(|a| {
                    !RESERVED
                        .iter()
                        .any(|(k, _)| same_key(k, a.get_id().as_str()))
                        && a.get_id() != "help"
                        && a.get_id() != "version"
                })
                .map(|a| a.get_long().unwrap_or(a.get_id().as_str()).to_string())
                .collect();
            return Err(at(
                s,
                format!(
                    "`marvel {}` has no argument `{}`; it takes {}",
                    spec.name,
                    s.key.name,
                    known.join(", ")
                ),
            ));
        };
        if arg.is_positional() {
            if s.values.len() != 1 {
                return Err(at(s, "expected one value".into()));
            }
            positional.push((arg.get_index().unwrap_or(0), s.values[0].to_string()));
            continue;
        }
        let long = arg.get_long().unwrap_or(arg.get_id().as_str());
        let is_switch = matches!(
            arg.get_action(),
            clap::ArgAction::SetTrue | clap::ArgAction::SetFalse
        );
        if is_switch {
            match s.values.as_slice() {
                [SweepValue::Bool(true)] => flags.push(format!("--{long}")),
                [SweepValue::Bool(false)] => {}
                _ => {
                    return Err(at(
                        s,
                        format!("`{long}` is a switch: expected true or false"),
                    ))
                }
            }
            continue;
        }
        if s.values.len() > 1
            && !matches!(arg.get_action(), clap::ArgAction::Append)
            && arg.get_value_delimiter().is_none()
        {
            return Err(at(s, format!("`--{long}` takes one value")));
        }
        if let Some(d) = arg.get_value_delimiter() {
            let joined: Vec<String> = s.values.iter().map(|v| v.to_string()).collect();
            flags.push(format!("--{long}={}", joined.join(&d.to_string())));
        } else {
            for v in &s.values {
                flags.push(format!("--{long}={v}"));
            }
        }
    }
    positional.sort_by_key(|(i, _)| *i);
    let mut argv = vec![spec.name.to_string()];
    argv.extend(flags);
    if !positional.is_empty() {
        argv.push("--".into());
        argv.extend(positional.into_iter().map(|(_, v)| v));
    }
    Ok(argv)
}

/// A cell's command line with the runner's arguments added before the positionals.
pub fn with_runner_args(argv: &[String], runner: Vec<String>) -> Vec<String> {
    let split = argv.iter().position(|a| a == "--").unwrap_or(argv.len());
    let mut out = argv[..split].to_vec();
    out.extend(runner);
    out.extend(argv[split..].iter().cloned());
    out
}

/// Runs clap and the command's own check over a cell's full command line; an error names the
/// key it is about when the message lets us tell.
fn check_with_clap(
    spec: &CommandSpec,
    c: &CellSpec,
    full: &[String],
    file: &str,
    command_line: usize,
) -> Result<(), SweepError> {
    let result = spec
        .clap
        .clone()
        .no_binary_name(false)
        .try_get_matches_from(full)
        .map_err(|e| {
            let rendered = e.render().to_string();
            // clap's message up to its usage hint, on one line.
            let first = rendered
                .lines()
                .take_while(|l| !l.trim().is_empty())
                .map(str::trim)
                .collect::<Vec<_>>()
                .join(" ")
                .trim_start_matches("error: ")
                .to_string();
            let about = e
                .get(clap::error::ContextKind::InvalidArg)
                .map(|v| v.to_string());
            (first, about)
        })
        .and_then(|m| (spec.check)(&m).map_err(|msg| (msg, None)));
    let Err((message, about)) = result else {
        return Ok(());
    };
    let mentioned = |s: &Setting| {
        let arg = spec.clap.get_arguments().find(|a| {
            same_key(a.get_id().as_str(), &s.key.name)
                || a.get_long().is_some_and(|l| same_key(l, &s.key.name))
        });
        let Some(arg) = arg else { return false };
        let long = arg.get_long().map(|l| format!("--{l}"));
        let value_name = arg
            .get_value_names()
            .and_then(|v| v.first())
            .map(|v| v.to_string())
            .unwrap_or_else(|| arg.get_id().as_str().to_uppercase());
        let text = about.as_deref().unwrap_or(&message);
        long.as_deref().is_some_and(|l| {
            text.split(|ch: char| !(ch.is_ascii_alphanumeric() || ch == '-'))
                .any(|w| w == l)
        }) || (arg.is_positional() && text.contains(&value_name))
            || s.values.iter().any(|v| text.contains(&format!("`{v}`")))
    };
    Err(match c.settings.iter().find(|s| mentioned(s)) {
        Some(s) => SweepError::At {
            file: file.to_string(),
            line: s.key.line,
            key: s.key.name.clone(),
            message,
        },
        None => SweepError::At {
            file: file.to_string(),
            line: command_line,
            key: String::new(),
            message: format!("{} ({}): {message}", c.origin, describe(c)),
        },
    })
}

fn describe(c: &CellSpec) -> String {
    c.settings[..c.identity]
        .iter()
        .map(|s| format!("{} = {}", s.key.name, s.values[0]))
        .collect::<Vec<_>>()
        .join(", ")
}
