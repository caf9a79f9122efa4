//! End-to-end tests of faults around the command line: output paths that are not plain files,
//! a failing video encoder, bad numbers on the command line, and signals.

use std::os::unix::fs::{FileTypeExt, MetadataExt, PermissionsExt};
use std::path::Path;
use std::process::{Command, Output};

fn marvel(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_marvel"))
        .args(args)
        .output()
        .expect("the marvel binary runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn entries(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

fn rollout_to(out: &Path) -> Output {
    marvel(&[
        "rollout",
        "reacher",
        "--n",
        "2",
        "--horizon",
        "5",
        "--out",
        out.to_str().unwrap(),
    ])
}

#[test]
fn rollout_through_a_symlink_writes_its_target_and_keeps_the_link() {
    let dir = tempfile::tempdir().unwrap();
    let real = dir.path().join("real.h5");
    std::fs::write(&real, b"old").unwrap();
    let link = dir.path().join("link.h5");
    std::os::unix::fs::symlink("real.h5", &link).unwrap();
    let o = rollout_to(&link);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(std::fs::symlink_metadata(&link)
        .unwrap()
        .file_type()
        .is_symlink());
    assert_eq!(&std::fs::read(&real).unwrap()[..4], b"\x89HDF");
    assert_eq!(entries(dir.path()), vec!["link.h5", "real.h5"]);
}

#[test]
fn rollout_to_dev_null_leaves_the_device_node() {
    let o = rollout_to(Path::new("/dev/null"));
    assert!(o.status.success(), "{}", stderr(&o));
    let m = std::fs::symlink_metadata("/dev/null").unwrap();
    assert!(m.file_type().is_char_device());
}

#[test]
fn rollout_into_a_fifo_streams_the_file_and_keeps_the_fifo() {
    let dir = tempfile::tempdir().unwrap();
    let fifo = dir.path().join("pipe.h5");
    let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
    // SAFETY: a valid path string.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
    let reader = {
        let fifo = fifo.clone();
        std::thread::spawn(move || std::fs::read(fifo).unwrap())
    };
    let o = rollout_to(&fifo);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(&reader.join().unwrap()[..4], b"\x89HDF");
    assert!(std::fs::symlink_metadata(&fifo)
        .unwrap()
        .file_type()
        .is_fifo());
    assert_eq!(entries(dir.path()), vec!["pipe.h5"]);
}

#[test]
fn rollout_keeps_mode_600_and_hard_links_and_removes_a_killed_runs_temporary() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("r.h5");
    std::fs::write(&out, b"old").unwrap();
    std::fs::set_permissions(&out, std::fs::Permissions::from_mode(0o600)).unwrap();
    // What a run killed with SIGKILL leaves (its process id no longer exists).
    std::fs::write(dir.path().join(".r.h5.tmp4999999.0"), b"half").unwrap();
    let o = rollout_to(&out);
    assert!(o.status.success(), "{}", stderr(&o));
    let m = std::fs::metadata(&out).unwrap();
    assert_eq!(m.permissions().mode() & 0o777, 0o600);
    assert_eq!(entries(dir.path()), vec!["r.h5"]);

    let other = dir.path().join("other.h5");
    std::fs::hard_link(&out, &other).unwrap();
    let before = std::fs::read(&out).unwrap();
    let o = marvel(&[
        "rollout",
        "reacher",
        "--n",
        "3",
        "--horizon",
        "5",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let (a, b) = (
        std::fs::metadata(&out).unwrap(),
        std::fs::metadata(&other).unwrap(),
    );
    assert_eq!((a.ino(), a.nlink()), (b.ino(), 2));
    assert_ne!(
        std::fs::read(&other).unwrap(),
        before,
        "both links see the new file"
    );
}

/// A fake `ffmpeg` that answers `-version`, swallows the frames, writes `body` to its output
/// (the last argument) and exits with `status`.
fn fake_ffmpeg(dir: &Path, body: &str, status: i32) {
    let script = format!(
        "#!/bin/sh\nif [ \"$1\" = -version ]; then exit 0; fi\ncat > /dev/null\nfor last; do :; done\nprintf '{body}' > \"$last\"\nexit {status}\n"
    );
    let p = dir.join("ffmpeg");
    std::fs::write(&p, script).unwrap();
    std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o755)).unwrap();
}

fn render_with_path(path_dir: &Path, out: &Path, size: (&str, &str)) -> Output {
    let path = format!(
        "{}:{}",
        path_dir.display(),
        std::env::var("PATH").unwrap_or_default()
    );
    Command::new(env!("CARGO_BIN_EXE_marvel"))
        .args([
            "render",
            "reacher",
            "--steps",
            "10",
            "--width",
            size.0,
            "--height",
            size.1,
            "--out",
            out.to_str().unwrap(),
        ])
        .env("PATH", path)
        .output()
        .unwrap()
}

#[test]
fn an_encoder_that_exits_0_with_a_truncated_video_is_an_error_and_the_old_video_stays() {
    let bin = tempfile::tempdir().unwrap();
    // The first 12 bytes of an `ftyp` box that claims 32: what a full disk leaves.
    fake_ffmpeg(bin.path(), "\\000\\000\\000\\040ftypisom", 0);
    let dir = tempfile::tempdir().unwrap();
    let video = dir.path().join("v.mp4");
    std::fs::write(&video, b"the old video").unwrap();
    let o = render_with_path(bin.path(), &video, ("32", "24"));
    assert!(!o.status.success());
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert!(
        e.contains("v.mp4") && e.contains("incomplete") && e.contains("not changed"),
        "{e}"
    );
    assert!(!String::from_utf8_lossy(&o.stdout).contains("wrote"));
    assert_eq!(std::fs::read(&video).unwrap(), b"the old video");
    assert_eq!(entries(dir.path()), vec!["v.mp4"]);
}

#[test]
fn an_encoder_that_fails_is_an_error_and_the_old_video_stays() {
    let bin = tempfile::tempdir().unwrap();
    fake_ffmpeg(bin.path(), "", 1);
    let dir = tempfile::tempdir().unwrap();
    let video = dir.path().join("v.mp4");
    std::fs::write(&video, b"the old video").unwrap();
    let o = render_with_path(bin.path(), &video, ("32", "24"));
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("ffmpeg failed"), "{}", stderr(&o));
    assert_eq!(std::fs::read(&video).unwrap(), b"the old video");
}

#[test]
fn an_encoder_that_stops_reading_is_an_error_not_a_silent_death() {
    let bin = tempfile::tempdir().unwrap();
    let p = bin.path().join("ffmpeg");
    std::fs::write(
        &p,
        "#!/bin/sh\nif [ \"$1\" = -version ]; then exit 0; fi\necho 'No space left on device' >&2\nexit 1\n",
    )
    .unwrap();
    std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o755)).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let video = dir.path().join("v.mp4");
    std::fs::write(&video, b"the old video").unwrap();
    // A frame larger than a pipe's buffer: the write itself fails.
    let o = render_with_path(bin.path(), &video, ("640", "480"));
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("stopped reading frames"),
        "{}",
        stderr(&o)
    );
    assert!(
        stderr(&o).contains("No space left on device"),
        "{}",
        stderr(&o)
    );
    assert_eq!(std::fs::read(&video).unwrap(), b"the old video");
    assert_eq!(entries(dir.path()), vec!["v.mp4"]);
}

#[test]
fn bad_numbers_on_the_command_line_are_refused_naming_the_flag_before_any_output() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let run_s = run.to_str().unwrap();
    let cases: &[(&[&str], &str)] = &[
        (
            &["train", "--learning-rate", "nan", "--out", run_s],
            "--learning-rate",
        ),
        (
            &["train", "--learning-rate", "0", "--out", run_s],
            "--learning-rate",
        ),
        (
            &["train", "--max-parts", "0", "--out", run_s],
            "--max-parts",
        ),
        (&["train", "--margin=-1", "--out", run_s], "--margin"),
        (&["train", "--iters", "0", "--out", run_s], "--iters"),
        (
            &["train", "hopper", "--coverage", "inf", "--out", run_s],
            "--coverage",
        ),
        (
            &[
                "verify",
                "satellite",
                "--policy",
                "p.json",
                "--max-parts",
                "0",
            ],
            "--max-parts",
        ),
        (&["rollout", "reacher", "--n", "0", "--out", run_s], "--n"),
        (
            &["rollout", "reacher", "--threads", "0", "--out", run_s],
            "--threads",
        ),
        (
            &["render", "reacher", "--fps", "nan", "--out", run_s],
            "--fps",
        ),
        (
            &["render", "reacher", "--width", "0", "--out", run_s],
            "--width",
        ),
    ];
    for (args, flag) in cases {
        let o = marvel(args);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {}", stderr(&o));
        let e = stderr(&o);
        assert!(e.contains(flag) && e.contains("expected"), "{args:?}: {e}");
        assert!(
            entries(dir.path()).is_empty(),
            "{args:?} left {:?}",
            entries(dir.path())
        );
    }
}

#[test]
fn flags_of_the_other_kind_of_benchmark_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let run_s = run.to_str().unwrap();
    let o = marvel(&["train", "hopper", "--learning-rate", "0.1", "--out", run_s]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("--learning-rate does not apply"),
        "{}",
        stderr(&o)
    );
    let o = marvel(&[
        "train",
        "satellite",
        "--coverage",
        "3",
        "--keep-going",
        "--out",
        run_s,
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("--coverage, --keep-going do not apply"),
        "{}",
        stderr(&o)
    );
    let o = marvel(&["train", "satellite", "--nu", "0.1", "--out", run_s]);
    assert!(
        stderr(&o).contains("--gradient black-box"),
        "{}",
        stderr(&o)
    );
    assert!(entries(dir.path()).is_empty());
}

#[test]
fn diverging_weights_stop_the_run_naming_the_iteration_and_it_stays_readable() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let run_s = run.to_str().unwrap();
    let o = marvel(&[
        "train",
        "satellite",
        "--learning-rate",
        "1e308",
        "--iters",
        "5",
        "--quiet",
        "--out",
        run_s,
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("iteration 0: the policy's parameters are no longer finite"),
        "{}",
        stderr(&o)
    );
    let state = std::fs::read_to_string(run.join("state.json")).unwrap();
    let v: serde_json::Value = serde_json::from_str(&state).unwrap();
    assert_eq!(v["iteration"], 0, "{state}");
    assert!(v["theta"]
        .as_array()
        .unwrap()
        .iter()
        .all(|x| x.as_f64().is_some_and(f64::is_finite)));
    // Resuming reads the directory (and stops at the same step again, as it is deterministic).
    let o = marvel(&["train", "--resume", run_s, "--quiet"]);
    assert!(
        stderr(&o).contains("iteration 0: the policy's parameters"),
        "{}",
        stderr(&o)
    );
}

/// The iterations a run directory's state records.
fn iterations_done(run: &Path) -> usize {
    let Ok(text) = std::fs::read_to_string(run.join("state.json")) else {
        return 0;
    };
    let v: serde_json::Value = serde_json::from_str(&text).unwrap_or_default();
    v["iteration"].as_u64().unwrap_or(0) as usize
}

#[test]
fn sigint_sigterm_and_sighup_stop_training_resumably_with_128_plus_the_signal() {
    for (signal, code) in [
        (libc::SIGINT, 130),
        (libc::SIGTERM, 143),
        (libc::SIGHUP, 129),
    ] {
        let dir = tempfile::tempdir().unwrap();
        let run = dir.path().join("run");
        let run_s = run.to_str().unwrap();
        // A learning rate this small never verifies: the run lasts until it is stopped.
        let child = Command::new(env!("CARGO_BIN_EXE_marvel"))
            .args([
                "train",
                "satellite",
                "--learning-rate",
                "1e-12",
                "--iters",
                "1000000",
                "--quiet",
                "--out",
                run_s,
            ])
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let started = std::time::Instant::now();
        while iterations_done(&run) < 2 {
            assert!(started.elapsed().as_secs() < 120, "the run did not start");
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        // SAFETY: sending a signal to the child this test started.
        assert_eq!(unsafe { libc::kill(child.id() as libc::pid_t, signal) }, 0);
        let o = child.wait_with_output().unwrap();
        assert_eq!(
            o.status.code(),
            Some(code),
            "signal {signal}: {}",
            stderr(&o)
        );
        let out = String::from_utf8_lossy(&o.stdout);
        assert!(
            out.contains(&format!("continue with: marvel train --resume {run_s}")),
            "{out}"
        );
        let stopped_at = iterations_done(&run);
        assert!(stopped_at >= 2);
        let more = (stopped_at + 2).to_string();
        let o = marvel(&["train", "--resume", run_s, "--iters", &more, "--quiet"]);
        assert_eq!(o.status.code(), Some(2), "not verified: {}", stderr(&o));
        assert_eq!(iterations_done(&run), stopped_at + 2);
    }
}
