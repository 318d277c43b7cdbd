"""The ``rlsar`` command (docs/formats.md, "Commands").

Every expected failure becomes one line on standard error,
``rlsar: error: <what and where>``, and exit status 2; nothing is half-written.
Commands live by topic: :mod:`.offline` (localize, replay), :mod:`.simulation`
(simulate, evaluate, demo), :mod:`.hardware` (edge, run, keys) and
:mod:`.inventory`.
"""

from __future__ import annotations

import gc
import sys

import click

from rlsar.cli import (  # noqa: F401 - they register commands
    calibrate,
    configuration,
    doctor,
    hardware,
    inventory,
    offline,
    simulation,
)
from rlsar.cli.common import EXIT_BAD_INPUT, cli, one_line
from rlsar.errors import RlsarError, missing_dependency

__all__ = ["cli", "main", "run"]


def main(argv: list[str] | None = None) -> int:
    """Entry point: run the CLI, turning expected errors into one line and status 2."""
    try:
        cli.main(args=argv, prog_name="rlsar", standalone_mode=False)
    except click.exceptions.Exit as exc:
        return int(exc.exit_code)
    except click.ClickException as exc:
        click.echo(f"rlsar: error: {one_line(exc.format_message())}", err=True)
        return EXIT_BAD_INPUT
    except click.exceptions.Abort:
        click.echo("rlsar: aborted", err=True)
        return 130
    except RlsarError as exc:
        click.echo(f"rlsar: error: {one_line(str(exc))}", err=True)
        return EXIT_BAD_INPUT
    except ImportError as exc:  # an extra's library imported plainly (numba, matplotlib, ...)
        missing = missing_dependency(exc)
        if missing is None:
            raise
        click.echo(f"rlsar: error: {one_line(str(missing))}", err=True)
        return EXIT_BAD_INPUT
    return 0


def run() -> None:
    """The ``rlsar`` command: :func:`main`, then exit with its status.

    Every file is closed when ``main`` returns. The objects loaded by then
    (numba's types and registries, Arrow's) are frozen out of the garbage
    collector, so that the interpreter's last collections skip them: that
    saved 0.09 s of a 0.6 s ``rlsar localize``. The process frees them at exit.
    """
    code = main()
    gc.freeze()
    sys.exit(code)


if __name__ == "__main__":  # pragma: no cover
    run()
