"""The ``useek`` command line (typer). Each command is a thin layer over the library.

:mod:`.common` holds the apps, the options several commands share and the helpers; the commands
live in :mod:`.keypoints`, :mod:`.benchmarks`, :mod:`.grasp` and :mod:`.sim` (importing them registers them).
:func:`main` is the ``useek`` program: the error boundary around every command.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from useek.cli import benchmarks, grasp, keypoints, sim  # noqa: F401  (importing registers the commands)
from useek.cli.common import app, console, printable

#: The exit code of a command whose input was refused (as for a usage error).
INPUT_ERROR = 2


def describe_error(exc: BaseException) -> str:
    """One line for a failure: the message of an error that names its file and field (the
    package's own errors do), the file and the system's reason for an OS error, else the
    error's kind and message."""
    if isinstance(exc, OSError) and getattr(exc, "filename", None):
        text = f"{exc.filename}: {exc.strerror or type(exc).__name__}"
    elif isinstance(exc, (ValueError, KeyError)) and str(exc):
        text = str(exc).strip("'\"") if isinstance(exc, KeyError) else str(exc)
    else:
        text = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
    return printable(" ".join(text.split()))


def main(argv: Sequence[str] | None = None) -> None:
    """Run ``useek`` with ``argv`` (default: the process's arguments). A failure ends in one line
    naming the problem and exit code 2; ``--debug``, anywhere on the line, shows the traceback
    instead. Usage errors keep click's message and exit code."""
    args = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in args
    args = [a for a in args if a != "--debug"]
    try:
        code = app(args=args, prog_name="useek", standalone_mode=False)
    except SystemExit:
        raise
    except KeyboardInterrupt:
        console.print("interrupted")
        raise SystemExit(130) from None
    except Exception as exc:  # noqa: BLE001 - the boundary: every failure becomes one line
        if hasattr(exc, "show") and hasattr(exc, "exit_code"):  # click's usage errors and aborts
            exc.show()
            raise SystemExit(exc.exit_code) from None
        if debug:
            raise
        from rich.markup import escape

        console.print(f"[bold red]error:[/] {escape(describe_error(exc))} (add --debug for the traceback)", highlight=False, soft_wrap=True)
        raise SystemExit(INPUT_ERROR) from None
    raise SystemExit(code if isinstance(code, int) else 0)


__all__ = ["INPUT_ERROR", "app", "describe_error", "main"]
