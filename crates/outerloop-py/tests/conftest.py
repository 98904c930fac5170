"""Shared fixtures: the repository's folders and the `outerloop` command the results are
compared with (the binary `cargo test` / `cargo build` left in target/, else built here)."""

import json
import os
import pathlib
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[3]
EXPERIMENTS = ROOT / "experiments"
ROBOTS = ROOT / "crates" / "outerloop-spec" / "robots"


def _cli() -> pathlib.Path:
    target = pathlib.Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
    for profile in ("release", "debug"):
        exe = target / profile / "outerloop"
        if exe.exists():
            return exe
    subprocess.run(
        ["cargo", "build", "--locked", "-p", "outerloop-cli", "--bin", "outerloop"],
        cwd=ROOT,
        check=True,
    )
    return target / "debug" / "outerloop"


@pytest.fixture(scope="session")
def cli():
    """Runs the `outerloop` command; returns its stdout."""
    exe = _cli()

    def run(*args, cwd=None):
        p = subprocess.run(
            [str(exe), *map(str, args)], cwd=cwd, capture_output=True, text=True
        )
        assert p.returncode == 0, p.stderr
        return p.stdout

    return run


@pytest.fixture(scope="session")
def cli_json(cli):
    return lambda *args, **kw: json.loads(cli(*args, **kw))
