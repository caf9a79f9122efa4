"""Shared fixtures of the Python module's tests: the repository, the marvel binary and the
fixture policies."""

import os
import pathlib

import pytest

REPO = pathlib.Path(__file__).resolve().parents[2]
FIXTURES = pathlib.Path(__file__).resolve().parent / "fixtures"


@pytest.fixture(scope="session")
def marvel_bin():
    """The `marvel` command the module is compared against (`MARVEL_BIN`, as
    tests/python_module.rs sets it, or the release build of this repository)."""
    path = pathlib.Path(os.environ.get("MARVEL_BIN", REPO / "target" / "release" / "marvel"))
    if not path.exists():
        pytest.fail(f"{path} does not exist: build it with `cargo build --release` or set MARVEL_BIN")
    return path


@pytest.fixture(scope="session")
def verified_policy():
    """A lin-pendulum (Table 1) policy that marvel verified."""
    return FIXTURES / "lin_pendulum_verified.json"


@pytest.fixture(scope="session")
def unverified_policy():
    """A lin-pendulum policy that is not verified: it always outputs 0, and the open loop is unstable."""
    return FIXTURES / "lin_pendulum_zero_action.json"
