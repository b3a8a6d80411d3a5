"""``formation-gcs ARGS`` in the test's own process, for the tests of input the command refuses
before anything starts: the command's own code (:func:`gcs.cli.main.main`, which ``python -m
gcs.cli`` exits with), without a Python start and the planner's imports each time (about 2 s of CPU
a call).  Each such test file still runs one refusal as a process of its own."""

from __future__ import annotations

import contextlib
import io
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


@dataclass
class Ran:
    """What a command did: its exit code and what it printed."""

    returncode: int
    stdout: str
    stderr: str


def cli(*args) -> Ran:
    """``formation-gcs ARGS`` (each turned into a str), run from the checkout's root."""
    from gcs.cli.main import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.chdir(ROOT), contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main([str(a) for a in args])
    return Ran(code, out.getvalue(), err.getvalue())
