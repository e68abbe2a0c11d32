"""The ``uavjrc`` command line (docs/reference.md §5): the group, the entry point :func:`main`.

Bad input of any kind ends with exit status 2 and one line on stderr naming
the file, the field and what is wrong; output files are written atomically
and only once everything has succeeded; SIGTERM ends with 143 after the
writers removed their temporary files (docs/hardening.md). Each command group
is one module of this package (cli/solve.py, cli/mission.py, ...), added below.
"""

from __future__ import annotations

import signal
import sys
from collections.abc import Sequence
from typing import Any

import click

from ..core.errors import InputError
from .common import EXIT_BAD_INPUT, _echo
from .mission import export_cmd, mission_cmd, view_cmd
from .operate import operate_cmd
from .reproduce import reproduce_cmd
from .scenario import scenario
from .solve import compare_cmd, evaluate_cmd, solve_cmd
from .swarm import swarm_cmd


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="uavjrc")
def cli() -> None:
    """Plan UAV swarm deployments for joint radar-communication search and rescue (DJRC)."""


for _command in (
    scenario,
    solve_cmd,
    evaluate_cmd,
    compare_cmd,
    mission_cmd,
    export_cmd,
    view_cmd,
    reproduce_cmd,
    swarm_cmd,
    operate_cmd,
):
    cli.add_command(_command)


class _Terminated(SystemExit):
    """SIGTERM as an exception, so that ``finally`` blocks remove temporary files."""


#: The SIGTERM received, if any: a library that catches the exception (IPOPT in casadi) turns it into
#: KeyboardInterrupt, which ``main`` then still reports as a termination.
_received: list[int] = []


def _on_sigterm(signum: int, frame: Any) -> None:
    _received.append(signum)
    raise _Terminated(128 + signum)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: run the CLI, turning bad input into one line and exit status 2."""
    args = list(argv) if argv is not None else sys.argv[1:]
    if not args:  # the help, as help (not squashed into an error line)
        _echo(cli.get_help(click.Context(cli, info_name="uavjrc")))
        return 0
    previous = _install_sigterm()
    try:
        cli.main(args=args, prog_name="uavjrc", standalone_mode=False)
    except InputError as exc:
        _echo(f"uavjrc: error: {exc.one_line()}", err=True)
        return EXIT_BAD_INPUT
    except click.UsageError as exc:
        hint = f" (try 'uavjrc {exc.ctx.command_path.partition(' ')[2]} --help')" if exc.ctx else ""
        _echo(f"uavjrc: error: {' '.join(exc.format_message().split())}{hint}".replace("  ", " "), err=True)
        return EXIT_BAD_INPUT
    except MemoryError:
        _echo("uavjrc: error: out of memory: use a smaller scenario or a lighter method", err=True)
        return EXIT_BAD_INPUT
    except _Terminated as exc:
        _echo("uavjrc: terminated", err=True)
        return int(exc.code or 143)
    except (click.exceptions.Abort, KeyboardInterrupt):
        if _received:
            _echo("uavjrc: terminated", err=True)
            return 128 + _received[-1]
        click.echo("uavjrc: aborted", err=True)
        return 130
    except click.exceptions.Exit as exc:
        return int(exc.exit_code)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    return 0


def _install_sigterm() -> Any:
    """Turn SIGTERM into :class:`_Terminated` (main thread only); return the handler it replaces."""
    try:
        return signal.signal(signal.SIGTERM, _on_sigterm)
    except ValueError:  # not the main thread: leave signals alone
        return None


__all__ = ["cli", "main"]
