//! End-to-end tests of `marvel sweep`: planning, local runs (reuse, resume, failures, one
//! index), collection, and a real single-node Slurm cluster.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::marvel;

const SMALL: &str = r#"
name = "small"
command = "train"
[grid]
bench = ["magnetic-sup", "satellite"]
seed = [0, 1]
[options]
iters = 30
"#;

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// `results.csv` without the columns that measure time, which differ between any two runs.
fn csv_without_times(path: &Path) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(path).unwrap();
    let rows: Vec<Vec<String>> = text
        .lines()
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    let keep: Vec<usize> = rows[0]
        .iter()
        .enumerate()
        .filter(|(_, h)| !h.contains("seconds"))
        .map(|(i, _)| i)
        .collect();
    rows.iter()
        .map(|r| keep.iter().map(|&i| r[i].clone()).collect())
        .collect()
}

#[test]
fn a_sweep_plans_runs_reuses_and_collects_its_cells() {
    let tmp = tempfile::tempdir().unwrap();
    let file = write(tmp.path(), "small.toml", SMALL);
    let dir = tmp.path().join("sw");
    let (ok, out, err) = marvel(&["sweep", "plan", s(&file), "--out", s(&dir)]);
    assert!(ok, "{err}");
    assert!(out.contains("planned 4 cells"), "{out}");
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("manifest.json")).unwrap()).unwrap();
    let cells = manifest["cells"].as_array().unwrap();
    assert_eq!(cells.len(), 4);
    assert_eq!(cells[1]["name"], "0001-magnetic-sup-1");
    assert_eq!(
        cells[1]["argv"],
        serde_json::json!(["train", "--seed=1", "--iters=30", "--", "magnetic-sup"])
    );

    // Planning the same file again changes nothing.
    let (ok, out, _) = marvel(&["sweep", "plan", s(&file), "--out", s(&dir)]);
    assert!(ok && out.contains("nothing changed"), "{out}");

    let (ok, out, err) = marvel(&["sweep", "run", s(&dir), "--jobs", "2"]);
    assert!(ok, "{out}{err}");
    assert!(out.contains("4 done (0 reused), 0 failed"), "{out}");
    for c in cells {
        let run = dir.join(c["output"].as_str().unwrap());
        assert!(run.join("summary.json").is_file(), "{}", run.display());
    }
    // A second run reuses every finished cell.
    let (ok, out, _) = marvel(&["sweep", "run", s(&dir)]);
    assert!(ok && out.contains("4 done (4 reused)"), "{out}");

    let (ok, out, err) = marvel(&["sweep", "collect", s(&dir)]);
    assert!(ok, "{err}");
    assert!(out.contains("collected 4 cells (4 done)"), "{out}");
    let csv = std::fs::read_to_string(dir.join("results.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    assert_eq!(&header[..4], ["bench", "seed", "cell", "state"]);
    for col in [
        "verified",
        "iterations",
        "best_abstract_loss",
        "k",
        "parts",
        "seconds",
    ] {
        assert!(header.contains(&col), "{col} missing from {header:?}");
    }
    assert_eq!(csv.lines().count(), 5);
    assert!(csv
        .lines()
        .nth(3)
        .unwrap()
        .starts_with("satellite,0,0002-satellite-0,done,"));
    let md = std::fs::read_to_string(dir.join("results.md")).unwrap();
    assert!(md.contains("| magnetic-sup |"), "{md}");
    assert!(
        md.contains("| 352 |"),
        "the paper's iteration count is shown: {md}"
    );
    assert!(dir.join("plots/satellite-loss.png").is_file());

    // A changed file is refused unless --force, which moves the changed cells' outputs aside.
    let changed = write(
        tmp.path(),
        "small.toml",
        &SMALL.replace("iters = 30", "iters = 31"),
    );
    let (ok, _, err) = marvel(&["sweep", "plan", s(&changed), "--out", s(&dir)]);
    assert!(!ok && err.contains("give --force"), "{err}");
    let (ok, out, err) = marvel(&["sweep", "plan", s(&changed), "--out", s(&dir), "--force"]);
    assert!(ok, "{err}");
    assert!(out.contains("moved aside"), "{out}");
    let (_, out, _) = marvel(&["sweep", "status", s(&dir)]);
    assert!(out.contains("0 done") && out.contains("4 pending"), "{out}");
}

#[test]
fn sweep_file_errors_name_the_file_line_and_key_and_leave_no_directory() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("sw");
    let cases = [
        (
            "iters = 30",
            "iters = \"many\"",
            ":8: key `iters`: invalid value 'many'",
        ),
        (
            "iters = 30",
            "itres = 30",
            ":8: key `itres`: `marvel train` has no argument",
        ),
        ("\"satellite\"", "\"no-such-bench\"", ":5: key `bench`:"),
        (
            "seed = [0, 1]",
            "seed = []",
            ":6: key `seed`: an empty list",
        ),
        (
            "iters = 30",
            "iters = 30\nout = \"x\"",
            ":9: key `out`: is set by the sweep runner",
        ),
        (
            "command = \"train\"",
            "command = \"dance\"",
            ":3: key `command`",
        ),
    ];
    for (from, to, expected) in cases {
        let file = write(tmp.path(), "bad.toml", &SMALL.replace(from, to));
        let (ok, _, err) = marvel(&["sweep", "plan", s(&file), "--out", s(&dir)]);
        assert!(!ok, "{to}");
        assert!(
            err.contains(&format!("bad.toml{expected}")),
            "{to}: expected {expected:?} in {err}"
        );
        assert!(!dir.exists(), "{to}: a directory was left behind");
    }
}

#[test]
fn a_start_policy_of_the_wrong_shape_is_refused_at_plan_time_naming_the_file_and_benchmark() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("sw");
    let wide = write(
        tmp.path(),
        "wide.json",
        r#"{"kind": "linear", "obs_dim": 3, "act_dim": 1, "gain": [[0.0, 0.0, 0.0]], "bias": [0.0]}"#,
    );
    let text = SMALL.replace(
        "iters = 30",
        &format!("iters = 30\npolicy = {:?}", s(&wide)),
    );
    let file = write(tmp.path(), "bad.toml", &text);
    let (ok, _, err) = marvel(&["sweep", "plan", s(&file), "--out", s(&dir)]);
    assert!(!ok);
    assert!(err.contains("bad.toml:"), "{err}");
    assert!(
        err.contains(&format!("{}: 3 inputs, benchmark `", wide.display())),
        "{err}"
    );
    assert!(!dir.exists(), "a directory was left behind");
}

#[test]
fn a_failed_cell_is_recorded_with_its_error_while_the_others_go_on_and_is_retried_later() {
    let tmp = tempfile::tempdir().unwrap();
    let bench = tmp.path().join("mine.toml");
    std::fs::copy("benchmarks/magnetic-sup.toml", &bench).unwrap();
    let text = SMALL.replace("\"satellite\"", &format!("{:?}", s(&bench)));
    let file = write(tmp.path(), "s.toml", &text);
    let dir = tmp.path().join("sw");
    let (ok, _, err) = marvel(&["sweep", "plan", s(&file), "--out", s(&dir)]);
    assert!(ok, "{err}");
    // The benchmark file disappears after planning: its cells fail when they run.
    std::fs::remove_file(&bench).unwrap();
    let (ok, out, _) = marvel(&["sweep", "run", s(&dir)]);
    assert!(!ok, "a sweep with failed cells exits non-zero: {out}");
    assert!(out.contains("2 done (0 reused), 2 failed"), "{out}");
    let (_, out, _) = marvel(&["sweep", "status", s(&dir)]);
    assert!(out.contains("2 done") && out.contains("2 failed"), "{out}");
    assert!(
        out.contains("mine.toml"),
        "the failed cell's error is shown: {out}"
    );
    // Once the file is back, a later run retries the failed cells only.
    std::fs::copy("benchmarks/magnetic-sup.toml", &bench).unwrap();
    let (ok, out, err) = marvel(&["sweep", "run", s(&dir)]);
    assert!(ok, "{out}{err}");
    assert!(out.contains("4 done (2 reused), 0 failed"), "{out}");
}

#[test]
fn a_directory_with_other_files_can_be_planned_into_but_not_one_with_sweep_outputs() {
    let tmp = tempfile::tempdir().unwrap();
    let file = write(tmp.path(), "small.toml", SMALL);
    let dir = tmp.path().join("results");
    std::fs::create_dir(&dir).unwrap();
    std::fs::write(dir.join("README.md"), "notes").unwrap();
    let (ok, _, err) = marvel(&["sweep", "plan", s(&file), "--out", s(&dir)]);
    assert!(ok, "{err}");
    assert_eq!(
        std::fs::read_to_string(dir.join("README.md")).unwrap(),
        "notes"
    );
    let other = tmp.path().join("other");
    std::fs::create_dir_all(other.join("runs")).unwrap();
    let (ok, _, err) = marvel(&["sweep", "plan", s(&file), "--out", s(&other)]);
    assert!(
        !ok && err.contains("holds `runs` but no manifest.json"),
        "{err}"
    );
}

#[test]
fn index_runs_exactly_one_cell() {
    let tmp = tempfile::tempdir().unwrap();
    let file = write(tmp.path(), "small.toml", SMALL);
    let dir = tmp.path().join("sw");
    assert!(marvel(&["sweep", "plan", s(&file), "--out", s(&dir)]).0);
    let (ok, out, err) = marvel(&["sweep", "run", s(&dir), "--index", "2"]);
    assert!(ok, "{err}");
    assert!(out.contains("1 done"), "{out}");
    assert!(dir.join("runs/0002-satellite-0/summary.json").is_file());
    assert!(!dir.join("runs/0000-magnetic-sup-0").exists());
    let (ok, _, err) = marvel(&["sweep", "run", s(&dir), "--index", "4"]);
    assert!(!ok && err.contains("cells 0 to 3"), "{err}");
}

#[test]
fn an_interrupted_sweep_exits_130_and_a_later_run_resumes_its_cells() {
    let tmp = tempfile::tempdir().unwrap();
    // NPG runs its whole budget: long enough to be interrupted.
    let text = r#"
name = "long"
command = "train"
[grid]
bench = ["magnetic-sup"]
seed = [0]
[options]
method = "npg"
iters = 100000
"#;
    let file = write(tmp.path(), "long.toml", text);
    let dir = tmp.path().join("sw");
    assert!(marvel(&["sweep", "plan", s(&file), "--out", s(&dir)]).0);
    let child = Command::new(env!("CARGO_BIN_EXE_marvel"))
        .args(["sweep", "run", s(&dir)])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let run = dir.join("runs/0000-magnetic-sup-0");
    let t0 = Instant::now();
    while !run.join("config.json").is_file() && t0.elapsed() < Duration::from_secs(30) {
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_millis(800));
    // SAFETY: signalling the child this test started.
    unsafe {
        libc::kill(child.id() as libc::pid_t, libc::SIGINT);
    }
    let out = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(130), "{stdout}");
    assert!(
        stdout.contains("continue with: marvel sweep run"),
        "{stdout}"
    );
    let (_, status, _) = marvel(&["sweep", "status", s(&dir)]);
    assert!(status.contains("1 interrupted"), "{status}");
    // The next run resumes the run directory instead of starting over: with a budget a few
    // iterations past where it stopped, it finishes quickly.
    let state: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("state.json")).unwrap()).unwrap();
    let done = state["iteration"]
        .as_u64()
        .expect("state.json has the iteration");
    let manifest = std::fs::read_to_string(dir.join("manifest.json")).unwrap();
    std::fs::write(
        dir.join("manifest.json"),
        manifest.replace("--iters=100000", &format!("--iters={}", done + 3)),
    )
    .unwrap();
    let (ok, out, err) = marvel(&["sweep", "run", s(&dir)]);
    assert!(ok, "{out}{err}");
    assert!(err.contains("(resumed)"), "{err}");
    assert!(out.contains("1 done"), "{out}");
}

/// A single-node Slurm cluster for one test: munged, slurmctld and slurmd on localhost with
/// their own configuration, sockets and ports in a temporary directory; `Drop` stops exactly
/// the daemons it started.
struct Cluster {
    dir: tempfile::TempDir,
    daemons: Vec<std::process::Child>,
}

impl Cluster {
    fn conf(&self) -> PathBuf {
        self.dir.path().join("slurm.conf")
    }

    fn start() -> Cluster {
        use std::os::unix::fs::PermissionsExt;
        use std::os::unix::process::CommandExt;
        for program in ["munged", "slurmctld", "slurmd", "sbatch", "squeue", "sinfo"] {
            let found = std::env::var_os("PATH")
                .map(|p| std::env::split_paths(&p).any(|d| d.join(program).is_file()))
                .unwrap_or(false)
                || Path::new("/usr/sbin").join(program).is_file();
            assert!(
                found,
                "{program} is not installed: run `bash .ci/install-deps` (it installs slurm-wlm and munge)"
            );
        }
        let dir = tempfile::Builder::new()
            .prefix("marvel-slurm")
            .tempdir()
            .unwrap();
        let root = dir.path().to_path_buf();
        std::fs::set_permissions(&root, std::fs::Permissions::from_mode(0o755)).unwrap();
        let munge_dir = root.join("munge");
        std::fs::create_dir(&munge_dir).unwrap();
        std::fs::set_permissions(&munge_dir, std::fs::Permissions::from_mode(0o755)).unwrap();
        let (uid, gid) = user_ids("munge");
        std::os::unix::fs::chown(&munge_dir, Some(uid), Some(gid)).unwrap();
        let socket = munge_dir.join("sock");
        let mut cluster = Cluster {
            dir,
            daemons: Vec::new(),
        };
        let munged = Command::new(sbin("munged"))
            .arg("-F")
            .arg(format!("--socket={}", socket.display()))
            .arg(format!("--pid-file={}", munge_dir.join("pid").display()))
            .arg(format!("--log-file={}", munge_dir.join("log").display()))
            .arg(format!("--seed-file={}", munge_dir.join("seed").display()))
            .uid(uid)
            .gid(gid)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("munged starts");
        cluster.daemons.push(munged);
        wait_for("munged", || {
            Command::new("munge")
                .args(["-n", "-S"])
                .arg(&socket)
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .status()
                .is_ok_and(|s| s.success())
        });
        let (ctld_port, d_port) = (free_port(), free_port());
        let r = root.display();
        let conf = format!(
            "ClusterName=marveltest\nSlurmctldHost=localhost\nSlurmUser=root\nAuthType=auth/munge\n\
             AuthInfo=socket={sock}\nCredType=cred/munge\nStateSaveLocation={r}/state\n\
             SlurmdSpoolDir={r}/spool\nSlurmctldPidFile={r}/slurmctld.pid\nSlurmdPidFile={r}/slurmd.pid\n\
             SlurmctldLogFile={r}/slurmctld.log\nSlurmdLogFile={r}/slurmd.log\n\
             SlurmctldPort={ctld_port}\nSlurmdPort={d_port}\nProctrackType=proctrack/linuxproc\n\
             TaskPlugin=task/none\nSelectType=select/cons_tres\nSelectTypeParameters=CR_CPU\n\
             JobAcctGatherType=jobacct_gather/none\nAccountingStorageType=accounting_storage/none\n\
             MpiDefault=none\nReturnToService=2\nNodeName=localhost CPUs=2 State=UNKNOWN\n\
             PartitionName=debug Nodes=localhost Default=YES MaxTime=INFINITE State=UP\n",
            sock = socket.display()
        );
        std::fs::create_dir(root.join("state")).unwrap();
        std::fs::create_dir(root.join("spool")).unwrap();
        std::fs::write(cluster.conf(), conf).unwrap();
        for (program, extra) in [("slurmctld", vec![]), ("slurmd", vec!["-N", "localhost"])] {
            let child = Command::new(sbin(program))
                .arg("-D")
                .args(extra)
                .arg("-f")
                .arg(cluster.conf())
                .env("SLURM_CONF", cluster.conf())
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .unwrap_or_else(|e| panic!("{program} starts: {e}"));
            cluster.daemons.push(child);
        }
        let conf = cluster.conf();
        wait_for("an idle node", || {
            Command::new("sinfo")
                .args(["-h", "-N", "-o", "%T"])
                .env("SLURM_CONF", &conf)
                .output()
                .is_ok_and(|o| String::from_utf8_lossy(&o.stdout).trim() == "idle")
        });
        cluster
    }

    fn queue_empty(&self) -> bool {
        Command::new("squeue")
            .arg("-h")
            .env("SLURM_CONF", self.conf())
            .output()
            .is_ok_and(|o| o.status.success() && o.stdout.is_empty())
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        // slurmd, slurmctld, munged: the reverse of their start.
        for child in self.daemons.iter_mut().rev() {
            // SAFETY: signalling a daemon this test started, by its PID.
            unsafe {
                libc::kill(child.id() as libc::pid_t, libc::SIGTERM);
            }
            let t0 = Instant::now();
            while child.try_wait().ok().flatten().is_none() {
                if t0.elapsed() > Duration::from_secs(10) {
                    let _ = child.kill();
                    let _ = child.wait();
                    break;
                }
                std::thread::sleep(Duration::from_millis(50));
            }
        }
    }
}

fn sbin(program: &str) -> PathBuf {
    let p = Path::new("/usr/sbin").join(program);
    if p.is_file() {
        p
    } else {
        PathBuf::from(program)
    }
}

fn user_ids(name: &str) -> (u32, u32) {
    let passwd = std::fs::read_to_string("/etc/passwd").unwrap();
    let line = passwd
        .lines()
        .find(|l| l.split(':').next() == Some(name))
        .unwrap_or_else(|| panic!("no user {name}: install munge"));
    let f: Vec<&str> = line.split(':').collect();
    (f[2].parse().unwrap(), f[3].parse().unwrap())
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn wait_for(what: &str, mut ready: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !ready() {
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "{what} not ready after 30 s"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

#[test]
fn a_sweep_under_slurm_gives_the_same_results_as_run_locally() {
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        eprintln!("skipped: starting slurmd and munged needs root (CI runs as root)");
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let file = write(tmp.path(), "small.toml", SMALL);
    let local = tmp.path().join("local");
    let slurm = tmp.path().join("slurm");
    assert!(marvel(&["sweep", "plan", s(&file), "--out", s(&local)]).0);
    assert!(marvel(&["sweep", "plan", s(&file), "--out", s(&slurm)]).0);
    let (ok, out, err) = marvel(&["sweep", "run", s(&local)]);
    assert!(ok, "{out}{err}");
    assert!(marvel(&["sweep", "collect", s(&local)]).0);

    let cluster = Cluster::start();
    let out = Command::new(env!("CARGO_BIN_EXE_marvel"))
        .args(["sweep", "submit", s(&slurm), "--cpus-per-task", "1"])
        .env("SLURM_CONF", cluster.conf())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("array job(s): ") && stdout.contains("collect job: "),
        "{stdout}"
    );
    let script = std::fs::read_to_string(slurm.join("sweep.sbatch")).unwrap();
    assert!(script.contains("#SBATCH --array=0-3"), "{script}");
    assert!(script.contains("#SBATCH --requeue"), "{script}");
    wait_for("the array and the collect job", || cluster.queue_empty());
    drop(cluster);
    let logs: Vec<String> = std::fs::read_dir(slurm.join("logs"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(
        logs.iter()
            .filter(|n| n.starts_with("slurm-") && !n.contains("collect"))
            .count(),
        4,
        "one Slurm log per array task: {logs:?}"
    );
    assert!(
        slurm.join("results.csv").is_file(),
        "the dependent job collected the sweep: {logs:?}"
    );
    assert_eq!(
        csv_without_times(&slurm.join("results.csv")),
        csv_without_times(&local.join("results.csv"))
    );
}

#[test]
fn submit_dry_run_writes_the_array_script_and_submits_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let file = write(tmp.path(), "small.toml", SMALL);
    let dir = tmp.path().join("sw");
    assert!(marvel(&["sweep", "plan", s(&file), "--out", s(&dir)]).0);
    let (ok, out, err) = marvel(&[
        "sweep",
        "submit",
        s(&dir),
        "--dry-run",
        "--partition",
        "gpu",
        "--time",
        "1:00:00",
        "--max-parallel",
        "2",
    ]);
    assert!(ok, "{err}");
    assert!(out.contains("sbatch --parsable --array=0-3%2"), "{out}");
    let script = std::fs::read_to_string(dir.join("sweep.sbatch")).unwrap();
    for line in [
        "#SBATCH --partition=gpu",
        "#SBATCH --time=1:00:00",
        "#SBATCH --array=0-3%2",
        "sweep run",
        "--index \"$(( ${MARVEL_SWEEP_OFFSET:-0} + SLURM_ARRAY_TASK_ID ))\"",
    ] {
        assert!(script.contains(line), "{line} missing from {script}");
    }
}
