"""marvel.verify, marvel.rollout and marvel.train against the `marvel` command."""

import json
import subprocess

import numpy as np
import pytest

import marvel


def cli_verify(marvel_bin, bench, policy):
    out = subprocess.run(
        [str(marvel_bin), "verify", bench, "--policy", str(policy), "--json"],
        capture_output=True,
        text=True,
    )
    return json.loads(out.stdout)


@pytest.mark.parametrize("which", ["verified_policy", "unverified_policy"])
def test_verify_gives_the_verdict_of_marvel_verify(request, marvel_bin, which):
    policy = request.getfixturevalue(which)
    cert = marvel.verify("lin-pendulum", policy)
    cli = cli_verify(marvel_bin, "lin-pendulum", policy)
    assert cert.verified == cli["verified"]
    assert cert.verdict == cli["verdict"]
    assert cert.scope == cli["scope"]
    mine = json.loads(cert.to_json())
    for key in ["benchmark", "parts", "verified_parts", "horizon", "parameters", "reason"]:
        assert mine[key] == cli[key], key
    # The loss is the same number (NaN/None compare as the CLI prints them).
    assert json.dumps(mine["loss"]) == json.dumps(cli["loss"])


def test_a_verified_policy_has_its_return_step_and_writes_a_certificate(verified_policy, tmp_path):
    out = tmp_path / "cert.json"
    cert = marvel.verify("lin-pendulum", verified_policy, out=out)
    assert cert.verified
    assert cert.loss == 0.0
    assert cert.scope["time"]["kind"] == "inductive" or "inductive" in json.dumps(cert.scope)
    assert isinstance(cert.k, int) and cert.k >= 1
    assert cert.certificate == str(out)
    assert json.loads(out.read_text())["verified"] is True


def test_an_unverified_policy_has_a_reason_and_no_scope(unverified_policy):
    cert = marvel.verify("lin-pendulum", unverified_policy)
    assert not cert.verified
    assert cert.scope is None and cert.k is None
    assert cert.reason


def test_a_missing_policy_file_is_a_file_not_found_error_naming_it(tmp_path):
    missing = tmp_path / "no-such-policy.json"
    with pytest.raises(FileNotFoundError, match="no-such-policy.json"):
        marvel.verify("lin-pendulum", missing)


def test_a_corrupt_policy_file_is_a_value_error_naming_it(tmp_path):
    bad = tmp_path / "bad-policy.json"
    bad.write_text("{ not json")
    with pytest.raises(ValueError, match="bad-policy.json"):
        marvel.verify("lin-pendulum", bad)


def test_an_unknown_benchmark_is_a_value_error_naming_it(verified_policy):
    with pytest.raises(ValueError, match="no-such-bench"):
        marvel.verify("no-such-bench", verified_policy)


def test_rollout_arrays_follow_the_hdf5_layout(tmp_path):
    log = marvel.rollout("hopper", 3, 7, threads=2, horizon=40, out=tmp_path / "r.h5")
    n = 3
    lengths = log["lengths"]
    assert lengths.dtype == np.int64 and lengths.shape == (n,)
    assert log["attrs"]["layout_version"] == 2
    assert log["attrs"]["rollouts"] == n
    so, st = log["state_offsets"], log["step_offsets"]
    assert so.dtype == np.int64 and st.dtype == np.int64
    assert so.tolist() == [0, *np.cumsum(lengths + 1).tolist()]
    assert st.tolist() == [0, *np.cumsum(lengths).tolist()]
    steps = int(lengths.sum())
    assert log["states"].shape == (n + steps, len(log["columns"]["states"]))
    assert log["observations"].shape == (n + steps, 11)
    assert log["actions"].shape == (steps, 3)
    assert log["rewards"].shape == (steps,)
    assert log["terminated"].shape == (n,) and log["diverged"].shape == (n,)
    # The same names and values as the file itself.
    h5py = pytest.importorskip("h5py")
    with h5py.File(tmp_path / "r.h5") as f:
        assert set(f.keys()) == set(log) - {"attrs", "columns", "units"}
        for name in f.keys():
            np.testing.assert_array_equal(f[name][()], log[name])


def test_rollout_is_seed_deterministic_whatever_the_threads():
    a = marvel.rollout("reacher", 4, 3, threads=1)
    b = marvel.rollout("reacher", 4, 3, threads=2)
    c = marvel.rollout("reacher", 4, 4, threads=2)
    for name in ["states", "observations", "actions", "rewards", "lengths"]:
        np.testing.assert_array_equal(a[name], b[name])
    assert not np.array_equal(a["observations"], c["observations"])


def test_rollout_of_an_unknown_task_is_a_value_error():
    with pytest.raises(ValueError, match="unknown task"):
        marvel.rollout("no-such-task", 1, 0)


def test_train_returns_the_run_summary(tmp_path):
    out = tmp_path / "run"
    summary = marvel.train("lin-pendulum", out, seed=0, iters=300)
    on_disk = json.loads((out / "summary.json").read_text())
    assert summary == on_disk
    assert summary["benchmark"] == "lin-pendulum"
    assert summary["iterations"] >= 1


def test_train_into_an_existing_run_directory_is_an_error(tmp_path):
    out = tmp_path / "run"
    marvel.train("lin-pendulum", out, iters=1)
    with pytest.raises((ValueError, FileExistsError, RuntimeError), match="run"):
        marvel.train("lin-pendulum", out, iters=1)


def test_ctrl_c_stops_a_training_after_an_iteration_and_leaves_it_resumable(tmp_path):
    import signal
    import sys
    import time

    out = tmp_path / "run"
    script = (
        "import marvel, sys\n"
        f"marvel.train('lin-pendulum', {str(out)!r}, method='npg', iters=1000000)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", script], stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 60
    while not (out / "progress.csv").exists() or (out / "progress.csv").read_text().count("\n") < 3:
        assert time.time() < deadline, "the training did not start"
        assert proc.poll() is None, proc.stderr.read()
        time.sleep(0.1)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode != 0
    assert "KeyboardInterrupt" in err
    state = json.loads((out / "state.json").read_text())
    assert not state["done"] and state["iteration"] >= 1
    summary = marvel.train(resume=out, iters=state["iteration"] + 1)
    assert summary["iterations"] == state["iteration"] + 1
