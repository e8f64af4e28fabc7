"""Shared helpers of grove's Python tests."""

import os
import pathlib
import signal

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
DATA = ROOT / "tests" / "data" / "gym"


def reference_binary() -> pathlib.Path:
    """The Rust planner's side of the planner parity test: `examples/plan_reference.rs`,
    built by `cargo test --release` (or `cargo build --release --example plan_reference`).
    In CI it must be there; elsewhere its absence skips the tests that need it."""
    env = os.environ.get("GROVE_PLAN_REFERENCE")
    path = pathlib.Path(env) if env else ROOT / "target" / "release" / "examples" / "plan_reference"
    if not path.is_file():
        msg = (
            f"{path} is missing: build it with `cargo build --release --example plan_reference` "
            "(or set GROVE_PLAN_REFERENCE)"
        )
        if os.environ.get("CI"):
            pytest.fail(msg)
        pytest.skip(msg)
    return path


@pytest.fixture
def sigint_raises():
    """Python's own SIGINT handler (KeyboardInterrupt) for the test, whatever the process
    inherited (a shell starts background jobs with SIGINT ignored)."""
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)
