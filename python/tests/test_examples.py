"""The Python examples are code: every examples/python/*.py runs to its end (each checks its own
result: the mctx port against mctx where mctx is installed, the Python game ends in a draw, the
Gymnasium taxis deliver)."""

import pathlib
import subprocess
import sys

import pytest

EXAMPLES = sorted((pathlib.Path(__file__).resolve().parents[2] / "examples" / "python").glob("*.py"))


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.name)
def test_example_runs(path, tmp_path):
    done = subprocess.run([sys.executable, str(path)], cwd=tmp_path, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, f"{path.name} failed:\n{done.stdout}\n{done.stderr}"


def test_the_examples_are_there():
    names = {p.name for p in EXAMPLES}
    assert {"mctx_port.py", "python_env.py", "two_player.py", "plan.py"} <= names
