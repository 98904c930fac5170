"""Shared fixtures: the repository's folders and the `outerloop` command the results are
compared with (the newest binary `cargo test` / `cargo build` left in target/, else built
here)."""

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
    # The newest build (a stale release binary must not stand in for the code under test).
    built = [target / p / "outerloop" for p in ("release", "debug")]
    built = [b for b in built if b.exists()]
    if built:
        return max(built, key=lambda b: b.stat().st_mtime)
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
