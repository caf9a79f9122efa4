//! End-to-end tests of the `marvel` binary: the listed tasks, HDF5 output that matches across
//! thread counts, video output, and the bad inputs (each a one-line error naming the culprit,
//! a non-zero exit and no partial output file).

use std::path::Path;
use std::process::{Command, Output};

use marvel::rollout::hdf5_log::read_batch;

fn marvel(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_marvel"))
        .args(args)
        .output()
        .expect("the marvel binary runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Asserts a failed run with a single-line error mentioning every `needle`.
fn assert_one_line_error(o: &Output, needles: &[&str]) {
    assert!(
        !o.status.success(),
        "expected failure, got success; stdout: {}",
        String::from_utf8_lossy(&o.stdout)
    );
    let err = stderr(o);
    assert_eq!(
        err.trim_end().lines().count(),
        1,
        "one line expected, got: {err}"
    );
    assert!(err.starts_with("marvel: error: "), "{err}");
    for n in needles {
        assert!(err.contains(n), "error should mention {n:?}: {err}");
    }
}

fn entries(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect()
}

#[test]
fn tasks_lists_the_five_tasks_with_gym_and_verification_dims() {
    let o = marvel(&["tasks"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    let rows: Vec<Vec<&str>> = text
        .lines()
        .skip(1)
        .map(|l| l.split_whitespace().collect())
        .collect();
    let expect = [
        ("hopper", "11", "3", "11"),
        ("reacher", "11", "2", "9"),
        ("pusher", "23", "7", "20"),
        ("thrower", "23", "7", "19"),
        ("double-pendulum", "11", "1", "6"),
    ];
    assert_eq!(rows.len(), expect.len(), "{text}");
    for (row, (name, obs, act, verif)) in rows.iter().zip(expect) {
        assert_eq!(
            (row[0], row[2], row[3], row[4]),
            (name, obs, act, verif),
            "{text}"
        );
    }
}

#[test]
fn rollout_files_are_identical_with_one_and_two_threads_and_readable() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a.h5");
    let b = dir.path().join("b.h5");
    for (out, threads) in [(&a, "1"), (&b, "2")] {
        let o = marvel(&[
            "rollout",
            "hopper",
            "--n",
            "12",
            "--horizon",
            "100",
            "--seed",
            "7",
            "--threads",
            threads,
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    let (ba, ma) = read_batch(&a).unwrap();
    let (bb, mb) = read_batch(&b).unwrap();
    assert_eq!(ba, bb);
    assert_eq!(ma, mb);
    assert_eq!(
        (ba.n, ba.horizon, ba.state_dim, ba.act_dim, ba.seed),
        (12, 100, 11, 3, 7)
    );
    assert_eq!(ba.task, "hopper");
    assert_eq!(
        entries(dir.path()).len(),
        2,
        "no temporary files left: {:?}",
        entries(dir.path())
    );
}

#[test]
fn render_writes_a_video_and_png_frames() {
    let dir = tempfile::tempdir().unwrap();
    let video = dir.path().join("v.gif");
    let frames = dir.path().join("frames");
    let o = marvel(&[
        "render",
        "hopper",
        "--steps",
        "40",
        "--width",
        "64",
        "--height",
        "48",
        "--fps",
        "25",
        "--out",
        video.to_str().unwrap(),
        "--frames",
        frames.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(std::fs::metadata(&video).unwrap().len() > 100);
    let pngs = entries(&frames);
    assert!(
        pngs.len() >= 8,
        "40 steps of 8 ms at 25 fps give at least 8 frames, got {}",
        pngs.len()
    );
    let decoder = png::Decoder::new(std::io::BufReader::new(
        std::fs::File::open(frames.join("frame_00000.png")).unwrap(),
    ));
    let reader = decoder.read_info().unwrap();
    assert_eq!((reader.info().width, reader.info().height), (64, 48));
}

#[test]
fn a_pusher_video_lasts_its_simulated_time() {
    // 20 steps of 0.05 s = 1 s: at 30 fps the video has 1 + 30 frames (one step per frame
    // would give 21 and play 1.5x too fast).
    let dir = tempfile::tempdir().unwrap();
    let video = dir.path().join("p.gif");
    let o = marvel(&[
        "render",
        "pusher",
        "--steps",
        "20",
        "--width",
        "32",
        "--height",
        "24",
        "--out",
        video.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("pusher: 31 frames (32x24, 30 fps)"), "{out}");
}

#[test]
fn unknown_task_is_named_with_the_known_ones() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.h5");
    let o = marvel(&["rollout", "walker", "--out", out.to_str().unwrap()]);
    assert_one_line_error(
        &o,
        &["unknown task \"walker\"", "hopper", "double-pendulum"],
    );
    assert!(entries(dir.path()).is_empty());
}

#[test]
fn missing_mjcf_file_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.h5");
    let o = marvel(&[
        "rollout",
        "hopper",
        "--model",
        "/no/such/hopper.xml",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_one_line_error(&o, &["/no/such/hopper.xml", "No such file"]);
    assert!(entries(dir.path()).is_empty());
}

#[test]
fn malformed_mjcf_file_gets_the_loader_message_and_file_name() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("broken.xml");
    std::fs::write(&bad, "<mujoco>\n  <worldbody>\n    <body name=\"a\">\n      <geom type=\"sphere\" size=\"oops\"/>\n").unwrap();
    let out = dir.path().join("x.h5");
    let o = marvel(&[
        "rollout",
        "hopper",
        "--model",
        bad.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_one_line_error(&o, &["broken.xml", "cannot load MJCF model"]);
    assert_eq!(entries(dir.path()), vec!["broken.xml".to_string()]);
}

#[test]
fn policy_of_the_wrong_shape_is_named_with_the_expected_dims() {
    let dir = tempfile::tempdir().unwrap();
    let policy = dir.path().join("small.json");
    std::fs::write(
        &policy,
        r#"{"kind": "linear", "obs_dim": 2, "act_dim": 1, "gain": [[1.0, 2.0]], "bias": [0.0]}"#,
    )
    .unwrap();
    let out = dir.path().join("x.h5");
    let o = marvel(&[
        "rollout",
        "hopper",
        "--policy",
        policy.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_one_line_error(&o, &["small.json", "hopper", "dimension 2", "11"]);
    assert!(!out.exists());
    let video = dir.path().join("v.gif");
    let o = marvel(&[
        "render",
        "hopper",
        "--policy",
        policy.to_str().unwrap(),
        "--out",
        video.to_str().unwrap(),
    ]);
    assert_one_line_error(&o, &["small.json"]);
    assert_eq!(entries(dir.path()), vec!["small.json".to_string()]);
}

#[test]
fn malformed_policy_json_gets_line_and_column() {
    let dir = tempfile::tempdir().unwrap();
    let policy = dir.path().join("bad.json");
    std::fs::write(&policy, "{\"kind\": \"linear\",\n \"obs_dim\": }").unwrap();
    let out = dir.path().join("x.h5");
    let o = marvel(&[
        "rollout",
        "hopper",
        "--policy",
        policy.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_one_line_error(&o, &["bad.json", "line 2"]);
    assert!(!out.exists());
}

#[test]
fn unwritable_output_paths_are_named_and_nothing_is_written() {
    let o = marvel(&[
        "rollout",
        "hopper",
        "--n",
        "2",
        "--out",
        "/no/such/dir/x.h5",
    ]);
    assert_one_line_error(&o, &["/no/such/dir/x.h5"]);
    let dir = tempfile::tempdir().unwrap();
    let o = marvel(&[
        "rollout",
        "hopper",
        "--n",
        "2",
        "--out",
        dir.path().to_str().unwrap(),
    ]);
    assert_one_line_error(&o, &["is a directory"]);
    let o = marvel(&[
        "render",
        "hopper",
        "--steps",
        "2",
        "--out",
        "/no/such/dir/v.mp4",
    ]);
    assert_one_line_error(&o, &["/no/such/dir/v"]);
    assert!(entries(dir.path()).is_empty());
}

#[test]
fn every_subcommand_has_help() {
    for sub in [
        &["tasks"][..],
        &["rollout"],
        &["render"],
        &["bench"],
        &["bench", "rollout"],
    ] {
        let mut args = sub.to_vec();
        args.push("--help");
        let o = marvel(&args);
        assert!(o.status.success(), "{sub:?}: {}", stderr(&o));
        assert!(
            String::from_utf8_lossy(&o.stdout).contains("Usage"),
            "{sub:?}"
        );
    }
}

#[test]
fn mp4_request_without_ffmpeg_falls_back_to_a_gif() {
    let dir = tempfile::tempdir().unwrap();
    let video = dir.path().join("v.mp4");
    let o = Command::new(env!("CARGO_BIN_EXE_marvel"))
        .args([
            "render",
            "reacher",
            "--steps",
            "10",
            "--width",
            "32",
            "--height",
            "24",
            "--out",
            video.to_str().unwrap(),
        ])
        .env("PATH", dir.path()) // no ffmpeg on this PATH
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(entries(dir.path()), vec!["v.gif".to_string()]);
    let gif = std::fs::read(dir.path().join("v.gif")).unwrap();
    assert_eq!(&gif[..6], b"GIF89a");
    assert!(String::from_utf8_lossy(&o.stdout).contains("v.gif"));
}

/// `marvel benchmarks | head -1`: when the reader closes the pipe, marvel ends quietly (killed by
/// SIGPIPE like `cat`, or finished if it wrote everything first), never a "Broken pipe" panic.
#[test]
fn a_closed_output_pipe_ends_marvel_without_a_panic() {
    use std::process::Stdio;
    let mut child = Command::new(env!("CARGO_BIN_EXE_marvel"))
        .arg("benchmarks")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the marvel binary runs");
    drop(child.stdout.take());
    let out = child.wait_with_output().expect("marvel ends");
    let err = stderr(&out);
    assert!(!err.contains("panicked"), "{err}");
    assert!(
        out.status.success() || out.status.code().is_none(),
        "exit {:?}: {err}",
        out.status
    );
}
