"""The one exception type that the command line turns into a one-line error and exit code 2."""


class UsageError(Exception):
    """Bad input from a person: a config field, a CLI argument, a file that cannot be written.

    The message must name the source (file and field, argument, address) and what was expected,
    in one line. :func:`ftf_offboard.cli.main` prints it as ``ftf-offboard: error: <message>``
    and exits with code 2, never with a traceback.
    """
