"""The command dispatcher: one-line errors, exit codes, and a closed pipe."""

from __future__ import annotations

import argparse
import subprocess
import sys
import tomllib
from pathlib import Path

from ftf_offboard.cli import attach_negative_values, build_parser

SECTION4 = Path(__file__).resolve().parent.parent / "ftf_offboard" / "data" / "section4.toml"


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "ftf_offboard.cli", *args], check=False, capture_output=True, text=True,
                          timeout=120)


def test_unknown_command_is_one_line_and_exit_2() -> None:
    result = _run("fligh")
    assert result.returncode == 2
    assert "invalid choice: 'fligh'" in result.stderr and "Traceback" not in result.stderr


def test_help_lists_every_command() -> None:
    result = _run("--help")
    assert result.returncode == 0
    for command in ("demo", "paper", "sim", "fly", "impair", "check", "plot"):
        assert command in result.stdout


def test_help_is_written_for_users_not_developers() -> None:
    result = _run("--help")
    assert "formation" in result.stdout and "ftf-offboard demo" in result.stdout
    for developer_word in ("configure(parser)", "run(args)", "subcommand module"):
        assert developer_word not in result.stdout


def test_version_prints_the_package_version() -> None:
    expected = tomllib.loads((SECTION4.parents[2] / "pyproject.toml").read_text())["project"]["version"]
    result = _run("--version")
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == f"ftf-offboard {expected}"


def test_a_reader_that_closes_the_pipe_gets_no_traceback() -> None:
    check = subprocess.Popen(
        [sys.executable, "-m", "ftf_offboard.cli", "check", str(SECTION4), "--offline"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    assert check.stdout is not None and check.stderr is not None
    check.stdout.readline()
    check.stdout.close()
    stderr = check.stderr.read()
    check.wait(timeout=120)
    assert "Traceback" not in stderr and "BrokenPipeError" not in stderr
    assert check.returncode in (0, 141)


def test_a_value_starting_with_a_minus_sign_is_the_options_value() -> None:
    """Southern latitudes and negative start points, written as a user types them."""
    args = build_parser("sim").parse_args(["sim", "--home", "-33.86,151.21,10", "--initial-positions",
                                           "-5,2,0;1,-3,0", "--speed", "-.5", "--lockstep"])
    assert (args.home, args.initial_positions, args.speed, args.lockstep) == (
        "-33.86,151.21,10", "-5,2,0;1,-3,0", -0.5, True)


def test_only_a_value_taking_option_takes_a_negative_looking_token() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--home")
    parser.add_argument("--count", type=int)
    parser.add_argument("--lockstep", action="store_true")
    assert attach_negative_values(["--lockstep", "-5,2,0"], parser) == ["--lockstep", "-5,2,0"]
    assert attach_negative_values(["--frob", "-5,2,0"], parser) == ["--frob", "-5,2,0"]
    assert attach_negative_values(["--home", "--lockstep"], parser) == ["--home", "--lockstep"]
    assert attach_negative_values(["--", "--home", "-1,2,3"], parser) == ["--", "--home", "-1,2,3"]
    assert attach_negative_values(["--home", "-1,2,3", "--count", "3"], parser) == ["--home=-1,2,3", "--count", "3"]
    result = _run("sim", "--lockstep", "-5,2,0")
    assert result.returncode == 2 and "unrecognized arguments: -5,2,0" in result.stderr, result.stderr
