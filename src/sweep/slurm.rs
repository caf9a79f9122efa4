//! Slurm job arrays: `DIR/sweep.sbatch` runs one cell per array task (`marvel sweep run DIR
//! --index I`), and a job that depends on the arrays runs `marvel sweep collect DIR`.
//!
//! Arrays longer than the cluster's `MaxArraySize` are split: each part is the same script
//! submitted with its own `--array` range and an offset in `MARVEL_SWEEP_OFFSET`, so array task
//! `i` of a part runs cell `offset + i`.

use std::path::{Path, PathBuf};
use std::process::Command;

use super::manifest::Manifest;
use super::SweepError;

/// `marvel sweep submit`'s settings.
#[derive(Debug, Clone, Default)]
pub struct SubmitOptions {
    pub partition: Option<String>,
    /// Slurm's time limit per array task (`--time`, e.g. `2:00:00`).
    pub time: Option<String>,
    pub cpus_per_task: usize,
    /// Array tasks running at once (`%M`).
    pub max_parallel: Option<usize>,
    pub dry_run: bool,
    /// The `marvel` executable the tasks run (an absolute path).
    pub exe: PathBuf,
    /// Largest array size; `None` asks `scontrol show config`.
    pub max_array_size: Option<usize>,
}

/// What `submit` wrote and submitted.
#[derive(Debug, Clone)]
pub struct Submitted {
    pub script: PathBuf,
    pub collect_script: PathBuf,
    /// Each part's `sbatch` command line.
    pub array_commands: Vec<Vec<String>>,
    pub collect_command: Vec<String>,
    /// Job ids (empty with `dry_run`).
    pub array_jobs: Vec<String>,
    pub collect_job: Option<String>,
}

/// A shell word in single quotes.
pub fn shell_quote(s: &str) -> String {
    if !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '/' | '.' | '_' | '-' | ':' | '='))
    {
        return s.to_string();
    }
    format!("'{}'", s.replace('\'', "'\\''"))
}

/// Slurm's `MaxArraySize` (the largest index is one less), from `scontrol show config`.
pub fn max_array_size() -> Option<usize> {
    let out = Command::new("scontrol")
        .args(["show", "config"])
        .output()
        .ok()?;
    if !out.status.success() {
        return None;
    }
    String::from_utf8_lossy(&out.stdout).lines().find_map(|l| {
        let (k, v) = l.split_once('=')?;
        (k.trim() == "MaxArraySize").then(|| v.trim().parse().ok())?
    })
}

fn check_slurm_word(what: &str, value: &str) -> Result<(), SweepError> {
    if value.is_empty() || value.chars().any(|c| c.is_whitespace() || c.is_control()) {
        return Err(SweepError::Dir {
            path: what.into(),
            message: format!("{value:?} is not a Slurm value (no spaces or control characters)"),
        });
    }
    Ok(())
}

/// The array script's text.
pub fn script(m: &Manifest, dir: &Path, opts: &SubmitOptions, first_array: &str) -> String {
    let d = dir.display().to_string();
    let mut s = String::new();
    s.push_str("#!/bin/bash\n");
    s.push_str(&format!(
        "# marvel sweep `{}`: array task i runs cell MARVEL_SWEEP_OFFSET + i of {} cells.\n",
        m.name,
        m.cells.len()
    ));
    s.push_str(&format!("#SBATCH --job-name=marvel-{}\n", m.name));
    s.push_str(&format!("#SBATCH --array={first_array}\n"));
    s.push_str(&format!(
        "#SBATCH --output={}\n",
        shell_quote(&format!("{d}/logs/slurm-%A_%a.out"))
    ));
    s.push_str("#SBATCH --requeue\n");
    s.push_str(&format!("#SBATCH --cpus-per-task={}\n", opts.cpus_per_task));
    if let Some(p) = &opts.partition {
        s.push_str(&format!("#SBATCH --partition={p}\n"));
    }
    if let Some(t) = &opts.time {
        s.push_str(&format!("#SBATCH --time={t}\n"));
    }
    s.push_str("set -eu\n");
    s.push_str(&format!(
        "exec {} sweep run {} --index \"$(( ${{MARVEL_SWEEP_OFFSET:-0}} + SLURM_ARRAY_TASK_ID ))\" --threads \"${{SLURM_CPUS_PER_TASK:-{}}}\"\n",
        shell_quote(&opts.exe.display().to_string()),
        shell_quote(&d),
        opts.cpus_per_task
    ));
    s
}

fn collect_script(m: &Manifest, dir: &Path, opts: &SubmitOptions) -> String {
    let d = dir.display().to_string();
    let mut s = String::new();
    s.push_str("#!/bin/bash\n");
    s.push_str(&format!(
        "# marvel sweep `{}`: collects results.csv, results.md and plots after the array.\n",
        m.name
    ));
    s.push_str(&format!("#SBATCH --job-name=marvel-{}-collect\n", m.name));
    s.push_str(&format!(
        "#SBATCH --output={}\n",
        shell_quote(&format!("{d}/logs/slurm-collect-%j.out"))
    ));
    s.push_str("#SBATCH --cpus-per-task=1\n");
    if let Some(p) = &opts.partition {
        s.push_str(&format!("#SBATCH --partition={p}\n"));
    }
    s.push_str("set -eu\n");
    s.push_str(&format!(
        "exec {} sweep collect {}\n",
        shell_quote(&opts.exe.display().to_string()),
        shell_quote(&d)
    ));
    s
}

/// The array parts: `(offset, "0-(n-1)%M")`.
pub fn parts(
    cells: usize,
    max_array_size: usize,
    max_parallel: Option<usize>,
) -> Vec<(usize, String)> {
    let size = max_array_size.max(1);
    let mut out = Vec::new();
    let mut offset = 0;
    while offset < cells {
        let n = (cells - offset).min(size);
        let mut range = if n == 1 {
            "0".to_string()
        } else {
            format!("0-{}", n - 1)
        };
        if let Some(m) = max_parallel {
            range.push_str(&format!("%{m}"));
        }
        out.push((offset, range));
        offset += n;
    }
    out
}

fn sbatch(args: &[String]) -> Result<String, SweepError> {
    let out = Command::new("sbatch")
        .args(args)
        .output()
        .map_err(|e| SweepError::Dir {
            path: "sbatch".into(),
            message: format!("cannot run sbatch ({e}); is Slurm installed and on PATH?"),
        })?;
    if !out.status.success() {
        return Err(SweepError::Dir {
            path: "sbatch".into(),
            message: format!(
                "{} failed: {}",
                args.join(" "),
                String::from_utf8_lossy(&out.stderr).trim()
            ),
        });
    }
    // `--parsable` prints `jobid` or `jobid;cluster`.
    let text = String::from_utf8_lossy(&out.stdout);
    let id = text.trim().split(';').next().unwrap_or("").to_string();
    if id.is_empty() || !id.chars().all(|c| c.is_ascii_digit()) {
        return Err(SweepError::Dir {
            path: "sbatch".into(),
            message: format!("unexpected output {:?}", text.trim()),
        });
    }
    Ok(id)
}

/// Writes `DIR/sweep.sbatch` and `DIR/collect.sbatch` and, unless `dry_run`, submits the array
/// parts and the dependent collect job.
pub fn submit(dir: &Path, opts: &SubmitOptions) -> Result<Submitted, SweepError> {
    let dir = std::path::absolute(dir).map_err(|e| SweepError::dir(dir, e.to_string()))?;
    let m = Manifest::read(&dir)?;
    if let Some(p) = &opts.partition {
        check_slurm_word("--partition", p)?;
    }
    if let Some(t) = &opts.time {
        check_slurm_word("--time", t)?;
    }
    if opts.cpus_per_task == 0 {
        return Err(SweepError::Dir {
            path: "--cpus-per-task".into(),
            message: "must be at least 1".into(),
        });
    }
    if opts.max_parallel == Some(0) {
        return Err(SweepError::Dir {
            path: "--max-parallel".into(),
            message: "must be at least 1".into(),
        });
    }
    let size = opts
        .max_array_size
        .or_else(|| if opts.dry_run { None } else { max_array_size() })
        .unwrap_or(1001);
    let parts = parts(m.cells.len(), size, opts.max_parallel);
    std::fs::create_dir_all(dir.join("logs"))
        .map_err(|e| SweepError::dir(&dir.join("logs"), e.to_string()))?;
    let script_path = dir.join("sweep.sbatch");
    let collect_path = dir.join("collect.sbatch");
    let text = script(&m, &dir, opts, &parts[0].1);
    crate::learn::run_dir::write_atomic(&script_path, text.as_bytes())
        .map_err(|e| SweepError::dir(&script_path, e.to_string()))?;
    crate::learn::run_dir::write_atomic(&collect_path, collect_script(&m, &dir, opts).as_bytes())
        .map_err(|e| SweepError::dir(&collect_path, e.to_string()))?;

    let array_commands: Vec<Vec<String>> = parts
        .iter()
        .map(|(offset, range)| {
            vec![
                "--parsable".into(),
                format!("--array={range}"),
                format!("--export=ALL,MARVEL_SWEEP_OFFSET={offset}"),
                script_path.display().to_string(),
            ]
        })
        .collect();
    let mut submitted = Submitted {
        script: script_path.clone(),
        collect_script: collect_path.clone(),
        array_commands: array_commands.clone(),
        collect_command: Vec::new(),
        array_jobs: Vec::new(),
        collect_job: None,
    };
    let dependency = |jobs: &[String]| {
        if jobs.is_empty() {
            "afterany:JOB".to_string()
        } else {
            format!("afterany:{}", jobs.join(":"))
        }
    };
    if !opts.dry_run {
        for args in &array_commands {
            submitted.array_jobs.push(sbatch(args)?);
        }
    }
    submitted.collect_command = vec![
        "--parsable".into(),
        format!("--dependency={}", dependency(&submitted.array_jobs)),
        collect_path.display().to_string(),
    ];
    if !opts.dry_run {
        submitted.collect_job = Some(sbatch(&submitted.collect_command)?);
    }
    Ok(submitted)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arrays_past_the_size_limit_split_into_parts_with_offsets() {
        assert_eq!(parts(5, 1001, None), [(0, "0-4".to_string())]);
        assert_eq!(
            parts(2500, 1001, Some(8)),
            [
                (0, "0-1000%8".to_string()),
                (1001, "0-1000%8".to_string()),
                (2002, "0-497%8".to_string())
            ]
        );
        assert_eq!(parts(1, 1001, None), [(0, "0".to_string())]);
    }

    #[test]
    fn shell_words_are_quoted_when_needed() {
        assert_eq!(shell_quote("/usr/bin/marvel"), "/usr/bin/marvel");
        assert_eq!(shell_quote("/a b/it's"), "'/a b/it'\\''s'");
    }
}
