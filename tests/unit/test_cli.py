"""The teleop console script."""

from __future__ import annotations

import subprocess
import sys

from common import __version__


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "lab.cli", *args], capture_output=True, text=True, timeout=60
    )


def test_version() -> None:
    res = run_cli("--version")
    assert res.returncode == 0
    assert res.stdout.strip() == f"passive-teleop {__version__}"


def test_help_lists_subcommands() -> None:
    res = run_cli("--help")
    assert res.returncode == 0
    assert "demo" in res.stdout


def test_a_command_imports_only_its_own_module() -> None:
    """``teleop slave`` does not pay for the plots' matplotlib (1.1 s of CPU at every daemon
    start when every subcommand was imported to build the parser)."""
    probe = (
        "import sys; from lab.cli import main\n"
        "try:\n    main(['slave', '--help'])\nexcept SystemExit:\n    pass\n"
        "print(sorted(m for m in ('lab.plots', 'matplotlib', 'lab.demo', 'master.cli') "
        "if m in sys.modules))"
    )
    res = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert "--pose" in res.stdout  # the slave's own options are there
    assert res.stdout.strip().splitlines()[-1] == "[]"
    res = run_cli("--help")
    for name in ("demo", "master", "slave", "router", "run", "plot", "replay"):
        assert name in res.stdout


def test_no_command_prints_help_and_fails() -> None:
    res = run_cli()
    assert res.returncode == 2
    assert "usage: teleop" in res.stdout


def test_print_config_round_trips_and_bad_values_fail_with_file_line_key_range(
    tmp_path,
) -> None:
    for cmd in ("slave", "master"):
        res = run_cli(cmd, "--print-config")
        assert res.returncode == 0, res.stderr
        path = tmp_path / f"{cmd}.toml"
        path.write_text(res.stdout)
        again = run_cli(cmd, "--config", str(path), "--print-config")
        assert again.returncode == 0 and again.stdout == res.stdout
    text = (tmp_path / "slave.toml").read_text()
    bad = text.replace("decel = 0.6", "decel = -2.0")
    line = bad.splitlines().index(next(x for x in bad.splitlines() if x.startswith("decel =")))
    (tmp_path / "bad.toml").write_text(bad)
    res = run_cli("slave", "--config", str(tmp_path / "bad.toml"))
    assert res.returncode == 2
    assert f"bad.toml:{line + 1}:" in res.stderr
    assert "robot.decel = -2.0 is out of range (allowed [0.01, 20])" in res.stderr


def test_bad_pose_and_missing_map_are_clear(tmp_path) -> None:
    res = run_cli("slave", "--pose", "1,2")
    assert res.returncode == 2 and "X,Y,THETA_DEG" in res.stderr
    res = run_cli("slave", "--world", str(tmp_path / "nope.map"))
    assert res.returncode == 2 and "nope.map" in res.stderr


def test_negative_numbers_are_values_of_the_flag_before_them() -> None:
    from lab.cli import build_parser, join_negative_values, valued_options

    parser = build_parser("slave")
    options = valued_options(parser)
    assert {"--pose", "--delay-ms", "--world"} <= options
    argv = ["slave", "--pose", "-5.157,8.727,180", "--world", "office"]
    assert join_negative_values(argv, options)[1] == "--pose=-5.157,8.727,180"
    args = parser.parse_args(join_negative_values(argv, options))
    assert args.pose[:2] == (-5.157, 8.727)
    # a flag without a value is left alone, and so is a value that is not a number
    assert join_negative_values(["--no-passivity", "-5"], options) == ["--no-passivity", "-5"]
    assert join_negative_values(["--world", "-x"], options) == ["--world", "-x"]


def test_a_negative_pose_runs_and_a_bad_one_names_the_flag() -> None:
    res = run_cli("slave", "--pose", "-5.157,8.727,180", "--print-config")
    assert res.returncode == 0, res.stderr
    res = run_cli("slave", "--pose", "-5.157,abc,180")
    assert res.returncode == 2
    assert "argument --pose" in res.stderr and "X,Y,THETA_DEG" in res.stderr
