//! Running a sweep's cells: every cell, or one (what a Slurm array task runs), each as its own
//! `marvel` process, up to `jobs` at a time.
//!
//! A finished cell is reused, an interrupted one resumed (`train --resume` for run
//! directories), and a failed one recorded with its error while the others go on; a later run
//! tries failed cells again. A cell is claimed by a lock file (`status/CELL.lock`: host, process
//! id and Slurm job) so two runners on one directory never run the same cell; a lock whose
//! runner has died on this host, or that a requeued Slurm task left, is taken over.
//!
//! **Why a process per cell.** A cell runs as `marvel COMMAND ARGS…`, the command a user would
//! type, and that command calls the same library entry as it does from a shell (`marvel train`:
//! `learn::train` or `learn::marvel_loop` in a run directory), so a cell's results are those of
//! the command line. The process boundary isolates what a thread could not: each cell's memory
//! (a MuJoCo model, a large HDF5 log) is returned to the system when it ends; SIGTERM from
//! `scancel` reaches every cell and each stops after its current iteration; and every cell has
//! its own rayon pool of `--threads` threads (`RAYON_NUM_THREADS`), so cells in parallel neither
//! share nor oversubscribe one global pool. A cell's summary is read back from its output
//! (`summary.json` of a run directory, or the one JSON line of a `--json` command).
//!
//! Exit codes of a cell's command: 0 done (and verified, for commands that verify), 2 ran but
//! not verified, 1 error, 129/130/143 interrupted by SIGHUP/SIGINT/SIGTERM.

use std::collections::VecDeque;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use serde::{Deserialize, Serialize};

use crate::learn::run_dir::write_atomic;

use super::manifest::{with_runner_args, Cell, CommandSpec, Manifest, OutputKind};
use super::SweepError;

/// The state of a cell.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CellState {
    Pending,
    Running,
    Done,
    Failed,
    Interrupted,
}

impl CellState {
    pub fn name(self) -> &'static str {
        match self {
            CellState::Pending => "pending",
            CellState::Running => "running",
            CellState::Done => "done",
            CellState::Failed => "failed",
            CellState::Interrupted => "interrupted",
        }
    }
}

/// `status/CELL.json`: the last attempt at a cell.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CellStatus {
    pub state: CellState,
    pub attempts: u32,
    pub host: String,
    /// Seconds since the Unix epoch.
    pub started: f64,
    pub finished: Option<f64>,
    /// Wall time of the last attempt.
    pub seconds: Option<f64>,
    pub exit_code: Option<i32>,
    pub signal: Option<i32>,
    /// The error the command printed, for failed cells.
    pub error: Option<String>,
    /// The one JSON object a one-shot command printed with `--json`.
    pub summary: Option<serde_json::Value>,
    /// The command line of the last attempt.
    pub command: Vec<String>,
    /// The cell's result was found finished and reused, not run by this attempt.
    #[serde(default)]
    pub reused: bool,
}

impl CellStatus {
    /// A record of an attempt on this host starting now, with nothing of its end known yet.
    fn begun(state: CellState, attempts: u32, command: Vec<String>) -> CellStatus {
        CellStatus {
            state,
            attempts,
            host: hostname(),
            started: now(),
            finished: None,
            seconds: None,
            exit_code: None,
            signal: None,
            error: None,
            summary: None,
            command,
            reused: false,
        }
    }
}

/// The lock of a cell being run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Lock {
    host: String,
    pid: u32,
    slurm_job: Option<String>,
}

pub fn status_path(dir: &Path, name: &str) -> PathBuf {
    dir.join("status").join(format!("{name}.json"))
}

fn lock_path(dir: &Path, name: &str) -> PathBuf {
    dir.join("status").join(format!("{name}.lock"))
}

pub fn log_paths(dir: &Path, name: &str) -> (PathBuf, PathBuf) {
    (
        dir.join("logs").join(format!("{name}.out")),
        dir.join("logs").join(format!("{name}.err")),
    )
}

/// This machine's host name.
pub fn hostname() -> String {
    let mut buf = [0u8; 256];
    // SAFETY: gethostname writes at most buf.len() bytes into buf.
    let rc = unsafe { libc::gethostname(buf.as_mut_ptr().cast(), buf.len()) };
    if rc != 0 {
        return "localhost".into();
    }
    let end = buf.iter().position(|&b| b == 0).unwrap_or(buf.len());
    String::from_utf8_lossy(&buf[..end]).into_owned()
}

fn pid_alive(pid: u32) -> bool {
    let Ok(pid) = libc::pid_t::try_from(pid) else {
        return false;
    };
    // SAFETY: signal 0 only checks that the process exists.
    let rc = unsafe { libc::kill(pid, 0) };
    rc == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
}

fn slurm_job() -> Option<String> {
    let job = std::env::var("SLURM_JOB_ID").ok()?;
    let task = std::env::var("SLURM_ARRAY_TASK_ID").unwrap_or_default();
    Some(format!("{job}.{task}"))
}

fn now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// Reads a cell's status file, if any.
pub fn read_status(dir: &Path, name: &str) -> Result<Option<CellStatus>, SweepError> {
    let path = status_path(dir, name);
    match std::fs::read_to_string(&path) {
        Ok(text) => serde_json::from_str(&text)
            .map(Some)
            .map_err(|e| SweepError::dir(&path, format!("corrupt status file: {e}"))),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(SweepError::dir(&path, e.to_string())),
    }
}

fn write_status(dir: &Path, name: &str, status: &CellStatus) -> Result<(), SweepError> {
    let path = status_path(dir, name);
    let json =
        serde_json::to_string_pretty(status).map_err(|e| SweepError::dir(&path, e.to_string()))?;
    write_atomic(&path, json.as_bytes()).map_err(|e| SweepError::dir(&path, e.to_string()))
}

/// Who holds a cell's lock, if anyone alive does.
enum Holder {
    Nobody,
    /// A live runner (or one on another host, which cannot be checked from here).
    Other(String),
}

fn holder(dir: &Path, name: &str) -> Holder {
    let Ok(text) = std::fs::read_to_string(lock_path(dir, name)) else {
        return Holder::Nobody;
    };
    let Ok(lock) = serde_json::from_str::<Lock>(&text) else {
        // A lock cut short by a crash between create and write: no runner holds it.
        return Holder::Nobody;
    };
    let here = hostname();
    let requeued = lock.slurm_job.is_some() && lock.slurm_job == slurm_job();
    if requeued || (lock.host == here && !pid_alive(lock.pid)) {
        return Holder::Nobody;
    }
    Holder::Other(format!("{} (process {})", lock.host, lock.pid))
}

/// Takes a cell's lock; `Ok(false)` when another live runner holds it.
fn claim(dir: &Path, name: &str) -> Result<bool, SweepError> {
    let path = lock_path(dir, name);
    let lock = Lock {
        host: hostname(),
        pid: std::process::id(),
        slurm_job: slurm_job(),
    };
    let json = serde_json::to_string(&lock).map_err(|e| SweepError::dir(&path, e.to_string()))?;
    for _ in 0..2 {
        match std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&path)
        {
            Ok(mut f) => {
                use std::io::Write;
                f.write_all(json.as_bytes())
                    .map_err(|e| SweepError::dir(&path, e.to_string()))?;
                return Ok(true);
            }
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => match holder(dir, name) {
                Holder::Other(_) => return Ok(false),
                Holder::Nobody => {
                    let _ = std::fs::remove_file(&path);
                }
            },
            Err(e) => return Err(SweepError::dir(&path, e.to_string())),
        }
    }
    Ok(false)
}

fn release(dir: &Path, name: &str) {
    let _ = std::fs::remove_file(lock_path(dir, name));
}

/// Whether a cell's output is complete: a run directory with its summary, or the output file.
fn output_complete(m: &Manifest, dir: &Path, cell: &Cell) -> bool {
    let out = m.output(dir, cell);
    match m.output_kind {
        OutputKind::RunDir => out.join("summary.json").is_file(),
        OutputKind::File => out.exists(),
    }
}

/// The state of a cell as `sweep status` reports it, with a note (host, error).
pub fn cell_state(
    m: &Manifest,
    dir: &Path,
    cell: &Cell,
) -> Result<(CellState, Option<CellStatus>, String), SweepError> {
    let status = read_status(dir, &cell.name)?;
    if let Holder::Other(who) = holder(dir, &cell.name) {
        return Ok((CellState::Running, status, format!("on {who}")));
    }
    let Some(s) = status else {
        if m.output_kind == OutputKind::RunDir && output_complete(m, dir, cell) {
            return Ok((CellState::Done, None, "finished run directory".into()));
        }
        return Ok((CellState::Pending, None, String::new()));
    };
    let state = match s.state {
        // A running record without a live lock: its runner died.
        CellState::Running => CellState::Interrupted,
        CellState::Done if !output_complete(m, dir, cell) => CellState::Pending,
        other => other,
    };
    let note = match state {
        CellState::Failed => s.error.clone().unwrap_or_default(),
        CellState::Interrupted if s.state == CellState::Running => {
            format!("its runner on {} stopped", s.host)
        }
        _ => String::new(),
    };
    Ok((state, Some(s), note))
}

/// How `run` runs.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Only this cell (a Slurm array task).
    pub index: Option<usize>,
    /// Cells at a time.
    pub jobs: usize,
    /// Threads per cell (`RAYON_NUM_THREADS`, and `--threads` for commands that take it).
    pub threads: usize,
    /// The `marvel` executable the cells run.
    pub exe: PathBuf,
}

/// What happened to one cell in a run.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    Started {
        cell: usize,
        resumed: bool,
    },
    Finished {
        cell: usize,
        state: CellState,
        seconds: f64,
        note: String,
    },
    Reused {
        cell: usize,
    },
    Skipped {
        cell: usize,
        why: String,
    },
}

/// Counts of a run.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RunReport {
    pub ran: usize,
    pub reused: usize,
    pub done: usize,
    pub failed: usize,
    pub interrupted: usize,
    pub skipped: usize,
    /// Wall time of the whole run, and the sum of the cells' own wall times.
    pub seconds: f64,
    pub cell_seconds: f64,
}

/// Runs the cells of the sweep in `dir`.
pub fn run(
    dir: &Path,
    spec: &CommandSpec,
    opts: &RunOptions,
    stop: &AtomicBool,
    on_event: &(dyn Fn(&Manifest, Event) + Sync),
) -> Result<RunReport, SweepError> {
    let start = Instant::now();
    let m = Manifest::read(dir)?;
    if m.command != spec.name {
        return Err(SweepError::dir(
            dir,
            format!("the manifest runs `{}`, not `{}`", m.command, spec.name),
        ));
    }
    let cells: Vec<usize> = match opts.index {
        Some(i) if i < m.cells.len() => vec![i],
        Some(i) => {
            return Err(SweepError::dir(
                dir,
                format!(
                    "--index {i}: the sweep has cells 0 to {}",
                    m.cells.len() - 1
                ),
            ))
        }
        None => (0..m.cells.len()).collect(),
    };
    for sub in ["runs", "status", "logs"] {
        std::fs::create_dir_all(dir.join(sub))
            .map_err(|e| SweepError::dir(&dir.join(sub), e.to_string()))?;
    }
    let queue = Mutex::new(cells.into_iter().collect::<VecDeque<_>>());
    let report = Mutex::new(RunReport::default());
    let children: Arc<Mutex<Vec<u32>>> = Arc::new(Mutex::new(Vec::new()));
    let first_error: Mutex<Option<SweepError>> = Mutex::new(None);
    let finished = AtomicBool::new(false);
    let jobs = opts.jobs.max(1);
    std::thread::scope(|scope| {
        // Forwards an interrupt to the running cells, which stop after their current
        // iteration and exit as interrupted.
        scope.spawn(|| {
            let mut sent = false;
            while !finished.load(Ordering::SeqCst) {
                if stop.load(Ordering::SeqCst) && !sent {
                    for &pid in children.lock().unwrap_or_else(|e| e.into_inner()).iter() {
                        if let Ok(pid) = libc::pid_t::try_from(pid) {
                            // SAFETY: sending SIGTERM to a child process this runner started.
                            unsafe {
                                libc::kill(pid, libc::SIGTERM);
                            }
                        }
                    }
                    sent = true;
                }
                std::thread::sleep(Duration::from_millis(20));
            }
        });
        let workers: Vec<_> = (0..jobs)
            .map(|_| {
                scope.spawn(|| loop {
                    if stop.load(Ordering::SeqCst) {
                        break;
                    }
                    let next = queue.lock().unwrap_or_else(|e| e.into_inner()).pop_front();
                    let Some(i) = next else { break };
                    match run_cell(&m, dir, spec, opts, &m.cells[i], stop, &children, on_event) {
                        Ok(outcome) => {
                            let mut r = report.lock().unwrap_or_else(|e| e.into_inner());
                            match outcome {
                                CellOutcome::Reused => {
                                    r.reused += 1;
                                    r.done += 1;
                                }
                                CellOutcome::Skipped => r.skipped += 1,
                                CellOutcome::Ran(state, secs) => {
                                    r.ran += 1;
                                    r.cell_seconds += secs;
                                    match state {
                                        CellState::Done => r.done += 1,
                                        CellState::Failed => r.failed += 1,
                                        _ => r.interrupted += 1,
                                    }
                                }
                            }
                        }
                        Err(e) => {
                            let mut slot = first_error.lock().unwrap_or_else(|e| e.into_inner());
                            if slot.is_none() {
                                *slot = Some(e);
                            }
                        }
                    }
                })
            })
            .collect();
        for w in workers {
            let _ = w.join();
        }
        finished.store(true, Ordering::SeqCst);
    });
    if let Some(e) = first_error.into_inner().unwrap_or_else(|e| e.into_inner()) {
        return Err(e);
    }
    let mut r = report.into_inner().unwrap_or_else(|e| e.into_inner());
    r.seconds = start.elapsed().as_secs_f64();
    Ok(r)
}

enum CellOutcome {
    Reused,
    Skipped,
    Ran(CellState, f64),
}

#[allow(clippy::too_many_arguments)]
fn run_cell(
    m: &Manifest,
    dir: &Path,
    spec: &CommandSpec,
    opts: &RunOptions,
    cell: &Cell,
    stop: &AtomicBool,
    children: &Mutex<Vec<u32>>,
    on_event: &(dyn Fn(&Manifest, Event) + Sync),
) -> Result<CellOutcome, SweepError> {
    if !claim(dir, &cell.name)? {
        let why = match holder(dir, &cell.name) {
            Holder::Other(who) => format!("running on {who}"),
            Holder::Nobody => "claimed by another runner".into(),
        };
        on_event(
            m,
            Event::Skipped {
                cell: cell.index,
                why,
            },
        );
        return Ok(CellOutcome::Skipped);
    }
    let result = run_claimed(m, dir, spec, opts, cell, stop, children, on_event);
    release(dir, &cell.name);
    result
}

#[allow(clippy::too_many_arguments)]
fn run_claimed(
    m: &Manifest,
    dir: &Path,
    spec: &CommandSpec,
    opts: &RunOptions,
    cell: &Cell,
    stop: &AtomicBool,
    children: &Mutex<Vec<u32>>,
    on_event: &(dyn Fn(&Manifest, Event) + Sync),
) -> Result<CellOutcome, SweepError> {
    let previous = read_status(dir, &cell.name)?;
    let output = m.output(dir, cell);
    let complete = output_complete(m, dir, cell);
    let done_before = previous
        .as_ref()
        .is_some_and(|s| s.state == CellState::Done);
    if complete && (done_before || m.output_kind == OutputKind::RunDir) {
        if !done_before {
            // A finished run directory without a status record (its runner died after the
            // command finished): record it.
            write_status(
                dir,
                &cell.name,
                &CellStatus {
                    finished: Some(now()),
                    reused: true,
                    ..CellStatus::begun(
                        CellState::Done,
                        previous.as_ref().map_or(0, |s| s.attempts),
                        Vec::new(),
                    )
                },
            )?;
        }
        on_event(m, Event::Reused { cell: cell.index });
        return Ok(CellOutcome::Reused);
    }

    // The command line: a fresh start, or `--resume` of an interrupted run directory.
    let mut resumed = false;
    let argv = match m.output_kind {
        OutputKind::RunDir if output.join("config.json").is_file() => {
            resumed = true;
            let mut argv = vec![
                cell.argv[0].clone(),
                format!("--resume={}", output.display()),
            ];
            argv.extend(
                cell.argv
                    .iter()
                    .filter(|a| a.starts_with("--iters="))
                    .cloned(),
            );
            if spec.clap.get_arguments().any(|a| a.get_id() == "quiet") {
                argv.push("--quiet".into());
            }
            argv
        }
        OutputKind::RunDir => {
            if output.exists() {
                let empty = std::fs::read_dir(&output)
                    .map(|mut d| d.next().is_none())
                    .unwrap_or(false);
                if !empty {
                    return fail_without_running(
                        m,
                        dir,
                        cell,
                        previous.as_ref(),
                        format!(
                            "{} exists and is not a run directory (no config.json); move it away to run this cell",
                            output.display()
                        ),
                        on_event,
                    );
                }
                let _ = std::fs::remove_dir(&output);
            }
            with_runner_args(&cell.argv, spec.runner_args(&output, Some(opts.threads)))
        }
        OutputKind::File => {
            if let Some(parent) = output.parent() {
                std::fs::create_dir_all(parent)
                    .map_err(|e| SweepError::dir(parent, e.to_string()))?;
            }
            with_runner_args(&cell.argv, spec.runner_args(&output, Some(opts.threads)))
        }
    };

    let (out_path, err_path) = log_paths(dir, &cell.name);
    let out_file =
        File::create(&out_path).map_err(|e| SweepError::dir(&out_path, e.to_string()))?;
    let err_file =
        File::create(&err_path).map_err(|e| SweepError::dir(&err_path, e.to_string()))?;
    let attempts = previous.as_ref().map_or(0, |s| s.attempts) + 1;
    let mut status = CellStatus::begun(CellState::Running, attempts, argv.clone());
    write_status(dir, &cell.name, &status)?;
    if stop.load(Ordering::SeqCst) {
        status.state = CellState::Interrupted;
        write_status(dir, &cell.name, &status)?;
        return Ok(CellOutcome::Ran(CellState::Interrupted, 0.0));
    }
    on_event(
        m,
        Event::Started {
            cell: cell.index,
            resumed,
        },
    );
    let clock = Instant::now();
    let spawned = Command::new(&opts.exe)
        .args(&argv)
        .env("RAYON_NUM_THREADS", opts.threads.to_string())
        .stdin(Stdio::null())
        .stdout(out_file)
        .stderr(err_file)
        .spawn();
    let mut child = match spawned {
        Ok(c) => c,
        Err(e) => {
            return Err(SweepError::dir(
                &opts.exe,
                format!("cannot start the cell's command: {e}"),
            ))
        }
    };
    let pid = child.id();
    children.lock().unwrap_or_else(|e| e.into_inner()).push(pid);
    let waited = child.wait();
    children
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .retain(|&p| p != pid);
    let seconds = clock.elapsed().as_secs_f64();
    let exit =
        waited.map_err(|e| SweepError::dir(&opts.exe, format!("waiting for a cell: {e}")))?;
    use std::os::unix::process::ExitStatusExt;
    status.exit_code = exit.code();
    status.signal = exit.signal();
    status.finished = Some(now());
    status.seconds = Some(seconds);
    let stderr_text = std::fs::read_to_string(&err_path).unwrap_or_default();
    status.state = match (exit.code(), exit.signal()) {
        (Some(0 | 2), _) => CellState::Done,
        (Some(129 | 130 | 143), _) => CellState::Interrupted,
        (None, Some(_)) if stop.load(Ordering::SeqCst) => CellState::Interrupted,
        _ => CellState::Failed,
    };
    if status.state == CellState::Done && m.output_kind == OutputKind::File {
        let stdout_text = std::fs::read_to_string(&out_path).unwrap_or_default();
        status.summary = stdout_text
            .lines()
            .rev()
            .find_map(|l| serde_json::from_str::<serde_json::Value>(l.trim()).ok())
            .filter(|v| v.is_object());
    }
    if status.state == CellState::Done && !output_complete(m, dir, cell) {
        status.state = CellState::Failed;
        status.error = Some(format!(
            "the command exited {} but left no {}",
            exit.code().unwrap_or(-1),
            output.display()
        ));
    }
    if status.state == CellState::Failed && status.error.is_none() {
        status.error = Some(error_line(&stderr_text, exit.code(), exit.signal()));
    }
    write_status(dir, &cell.name, &status)?;
    on_event(
        m,
        Event::Finished {
            cell: cell.index,
            state: status.state,
            seconds,
            note: status.error.clone().unwrap_or_default(),
        },
    );
    Ok(CellOutcome::Ran(status.state, seconds))
}

fn fail_without_running(
    m: &Manifest,
    dir: &Path,
    cell: &Cell,
    previous: Option<&CellStatus>,
    error: String,
    on_event: &(dyn Fn(&Manifest, Event) + Sync),
) -> Result<CellOutcome, SweepError> {
    let status = CellStatus {
        finished: Some(now()),
        seconds: Some(0.0),
        error: Some(error.clone()),
        ..CellStatus::begun(
            CellState::Failed,
            previous.map_or(0, |s| s.attempts) + 1,
            Vec::new(),
        )
    };
    write_status(dir, &cell.name, &status)?;
    on_event(
        m,
        Event::Finished {
            cell: cell.index,
            state: CellState::Failed,
            seconds: 0.0,
            note: error,
        },
    );
    Ok(CellOutcome::Ran(CellState::Failed, 0.0))
}

/// The error a failed command printed: its `marvel: error:` line, else its last line.
fn error_line(stderr: &str, code: Option<i32>, signal: Option<i32>) -> String {
    let line = stderr
        .lines()
        .rev()
        .find(|l| l.contains("error:"))
        .or_else(|| stderr.lines().rev().find(|l| !l.trim().is_empty()))
        .map(|l| l.trim().chars().take(500).collect::<String>());
    let how = match (code, signal) {
        (Some(c), _) => format!("exit code {c}"),
        (None, Some(s)) => format!("killed by signal {s}"),
        _ => "no exit status".into(),
    };
    match line {
        Some(l) => format!("{l} ({how})"),
        None => how,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_error_line_is_the_commands_own_error() {
        let e = error_line(
            "progress\nmarvel: error: --learning-rate must be positive\n",
            Some(1),
            None,
        );
        assert_eq!(
            e,
            "marvel: error: --learning-rate must be positive (exit code 1)"
        );
        assert_eq!(error_line("", None, Some(9)), "killed by signal 9");
    }

    #[test]
    fn a_lock_of_a_dead_process_on_this_host_is_taken_over_and_a_live_one_is_not() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(dir.path().join("status")).unwrap();
        // This process is alive: its lock is held.
        assert!(claim(dir.path(), "c").unwrap());
        assert!(!claim(dir.path(), "c").unwrap());
        release(dir.path(), "c");
        // A dead process's lock (pid beyond pid_max) is stale.
        let stale = Lock {
            host: hostname(),
            pid: 4_000_000_000,
            slurm_job: None,
        };
        std::fs::write(
            lock_path(dir.path(), "c"),
            serde_json::to_string(&stale).unwrap(),
        )
        .unwrap();
        assert!(claim(dir.path(), "c").unwrap());
        // A lock from another host cannot be checked: it is held.
        release(dir.path(), "c");
        let other = Lock {
            host: "elsewhere-host".into(),
            pid: 1,
            slurm_job: None,
        };
        std::fs::write(
            lock_path(dir.path(), "c"),
            serde_json::to_string(&other).unwrap(),
        )
        .unwrap();
        assert!(!claim(dir.path(), "c").unwrap());
    }
}
