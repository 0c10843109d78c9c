"""The teleop console script."""

from __future__ import annotations

import subprocess
import sys

from common import __version__


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "common.cli", *args], capture_output=True, text=True, timeout=60
    )


def test_version() -> None:
    res = run_cli("--version")
    assert res.returncode == 0
    assert res.stdout.strip() == f"passive-teleop {__version__}"


def test_help_lists_subcommands() -> None:
    res = run_cli("--help")
    assert res.returncode == 0
    assert "demo" in res.stdout


def test_no_command_prints_help_and_fails() -> None:
    res = run_cli()
    assert res.returncode == 2
    assert "usage: teleop" in res.stdout
