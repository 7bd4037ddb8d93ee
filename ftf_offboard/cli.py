"""The ``ftf-offboard`` command: one subcommand per job, each living in its own module.

Developer notes (the user-facing text is ``DESCRIPTION`` and ``EPILOG`` below): every subcommand
module exposes ``configure(parser)`` to declare its arguments and
``run(args) -> int`` to do the work. Modules are imported only when their command runs, so
``ftf-offboard paper`` never pays for the MAVLink stack.
"""

from __future__ import annotations

import argparse
import importlib
import os
import re
import sys
from collections.abc import Sequence
from pathlib import Path

from ftf_offboard.errors import UsageError

DESCRIPTION = (
    "Fly a formation of PX4 or ArduPilot quadrotors from a companion computer or ground station "
    "with a fixed-time formation controller, or try it first on built-in simulated vehicles."
)
EPILOG = (
    "Start with 'ftf-offboard demo' (simulated vehicles, no setup). "
    "'ftf-offboard COMMAND --help' describes each command."
)

#: subcommand -> (module implementing it, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("ftf_offboard.demo", "fly the paper's formation on built-in vehicles over MAVLink"),
    "paper": ("ftf_offboard.paper.cli", "reproduce Section 4 of the paper: figures and results"),
    "sim": ("ftf_offboard.sim.cli", "host simulated PX4-like quadrotors on MAVLink/UDP"),
    "fly": ("ftf_offboard.supervisor.cli", "fly a formation from a TOML config"),
    "agent": ("ftf_offboard.supervisor.agent_cli", "fly one vehicle (or a shard of them) of a formation as a distributed agent over MQTT"),
    "impair": ("ftf_offboard.impair", "relay UDP between supervisor and vehicles with seeded loss, delay and bursts"),
    "provision-signing": ("ftf_offboard.provision",
                          "give each vehicle the config's MAVLink 2 signing key (SETUP_SIGNING) and check it signs"),
    "check": ("ftf_offboard.check", "validate a TOML config and print what it describes"),
    "plot": ("ftf_offboard.plot", "draw the paper's figures from a run directory's logs"),
}


NEGATIVE_VALUE = re.compile(r"-\.?\d")
"""A token that starts like a negative number: after an option that takes a value, it is the value
(``--home -33.86,151.21,10``), where argparse, seeing commas, would take it for an unknown option."""


def attach_negative_values(arguments: list[str], parser: argparse.ArgumentParser) -> list[str]:
    """``--option -5,2,0`` rewritten as ``--option=-5,2,0`` for every option of ``parser`` (not
    its subcommands') that takes one value; every other token is left as it is."""
    actions = parser._option_string_actions
    out: list[str] = []
    tokens = iter(arguments)
    for token in tokens:
        action = actions.get(token)
        if token == "--":
            out.append(token)
            out.extend(tokens)
            break
        if action is not None and action.nargs is None and action.option_strings:
            value = next(tokens, None)
            if value is not None and NEGATIVE_VALUE.match(value):
                out.append(f"{token}={value}")
                continue
            out.append(token)
            if value is not None:
                out.append(value)
            continue
        out.append(token)
    return out


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line and exit code 2, and that reads a value
    starting with a minus sign as the value of the option before it (:func:`attach_negative_values`)."""

    def parse_known_args(self, args: Sequence[str] | None = None,  # type: ignore[override]
                         namespace: argparse.Namespace | None = None) -> tuple[argparse.Namespace, list[str]]:
        """Parse as argparse does, after :func:`attach_negative_values`."""
        arguments = list(sys.argv[1:] if args is None else args)
        return super().parse_known_args(attach_negative_values(arguments, self), namespace)

    def error(self, message: str) -> None:  # type: ignore[override]
        """Print ``message`` on one line and exit 2 (argparse's own convention)."""
        self.exit(2, f"{self.prog}: error: {message}\n")


def version() -> str:
    """The installed package's version; from a source checkout, the one in pyproject.toml."""
    from importlib import metadata

    try:
        return metadata.version("ftf-offboard")
    except metadata.PackageNotFoundError:
        pass
    import tomllib

    pyproject = Path(__file__).resolve().parent.parent / "pyproject.toml"
    try:
        return str(tomllib.loads(pyproject.read_text())["project"]["version"])
    except (OSError, KeyError, tomllib.TOMLDecodeError):
        return "unknown"


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """Build the parser; with ``only`` set, import and configure just that subcommand."""
    parser = _Parser(prog="ftf-offboard", description=DESCRIPTION, epilog=EPILOG)
    parser.add_argument("--version", action="version", version=f"ftf-offboard {version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser,
                                title="commands")
    sub.required = True
    for name, (module_name, help_text) in COMMANDS.items():
        command_parser = sub.add_parser(name, help=help_text, description=help_text)
        command_parser.set_defaults(_module=module_name)
        if only is None or name == only:
            importlib.import_module(module_name).configure(command_parser)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``ftf-offboard`` console script."""
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    arguments = list(sys.argv[1:] if argv is None else argv)
    chosen = next((a for a in arguments if not a.startswith("-")), None)
    args = build_parser(chosen if chosen in COMMANDS else None).parse_args(arguments)
    module = importlib.import_module(args._module)
    try:
        return int(module.run(args) or 0)
    except UsageError as error:
        print(f"ftf-offboard: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("ftf-offboard: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader went away (``ftf-offboard check ... | head``): stop quietly, as cat does.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141


if __name__ == "__main__":
    sys.exit(main())
