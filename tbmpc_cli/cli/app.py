"""The typer application and what every command shares: global options,
error handling (one line, the exit code of docs/design.md §2) and output.

A command module does::

    from tbmpc_cli.cli.app import app, command, out

    @app.command("sets")
    @command
    def sets_cmd(...):
        result = library_function(...)
        out.result(result.summary(), human_text)

Commands stay thin: parse, call one library function, print.
"""

from __future__ import annotations

import contextlib
import errno
import functools
import json
import signal
import sys
import threading
import time
import traceback
import warnings
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Iterator

import typer
from typer.core import TyperGroup

from tbmpc_cli import __version__
from tbmpc_cli.core.artifacts import describe_os_error, is_disk_error
from tbmpc_cli.core.errors import Interrupted, TbmpcError
from tbmpc_cli.stages.remedies import describe
from tbmpc_cli.stages.progress import echo_above

#: the options of :func:`_global`, accepted before or after the command (``tbmpc run CONFIG -q``)
GLOBAL_FLAGS = frozenset({"-q", "--quiet", "-v", "--verbose", "--debug"})


def hoist_global_options(args: list[str], commands: Iterable[str]) -> list[str]:
    """``args`` with the global flags that follow the command moved before it, so that click parses them
    as the group's (the commands take no option of those names); nothing after ``--`` is moved."""
    names = set(commands)
    at = next((i for i, a in enumerate(args) if a in names), None)
    if at is None:
        return list(args)
    tail = list(args[at + 1:])
    end = tail.index("--") if "--" in tail else len(tail)
    moved = [a for a in tail[:end] if a in GLOBAL_FLAGS]
    rest = [a for a in tail[:end] if a not in GLOBAL_FLAGS] + tail[end:]
    return [*args[:at], *moved, args[at], *rest]


class _Group(TyperGroup):
    """The command group: global options may follow the command too (:func:`hoist_global_options`)."""

    def parse_args(self, ctx: Any, args: list[str]) -> list[str]:
        return super().parse_args(ctx, hoist_global_options(args, self.commands))


HELP = """Quadrotor flight logs to a deployable Tube-Based MPC, and its validation.

\b
Quick start, from the repository root (the sample logs of data/):
  tbmpc inspect data/*.mcap --write-config my.yaml    # a starter config for these logs
  tbmpc run my.yaml -o build/my                       # every stage; report: build/my/report.html
  tbmpc run pipelines/ardrone2.yaml                   # the paper's AR.Drone setup, into build/ardrone2

The commands below are in pipeline order. Each reads the pipeline config with -c/--config (run takes it
as its argument), writes with -o/--out, prints a JSON summary with --json, and shows its options and an
example with tbmpc COMMAND -h. The global options -q, -v and --debug go before or after the command.
Exit codes: 0 success, 1 a check or the design failed, 2 bad input or usage, 3 a bug in tbmpc.
README.md has every command, key and artifact; docs/design.md the method.
"""

# rich_markup_mode=None: help is plain text, so brackets stay ("[s]", "[rad]") and click rewraps each
# paragraph to the terminal (a paragraph opened by \b keeps its lines: the examples)
app = typer.Typer(
    name="tbmpc",
    help=HELP,
    cls=_Group,
    rich_markup_mode=None,
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)

INTERNAL_ERROR_EXIT = 3


@dataclass
class Output:
    """Process-wide output settings from the global options."""

    quiet: bool = False
    verbose: bool = False
    debug: bool = False
    json: bool = False

    def info(self, text: str) -> None:
        """Human progress/info on stderr (silenced by --quiet and --json)."""
        if not self.quiet and not self.json:
            typer.echo(text, err=True)

    def detail(self, text: str) -> None:
        """Only with --verbose."""
        if self.verbose and not self.json:
            typer.echo(text, err=True)

    def warn(self, text: str) -> None:
        """Warnings always reach stderr, one line each (above a live progress bar, never glued to it)."""
        if not echo_above(f"warning: {text}"):
            typer.echo(f"warning: {text}", err=True)

    def result(self, summary: dict[str, Any], human: str) -> None:
        """The command's result: JSON summary on stdout with --json, else the human text."""
        if self.json:
            typer.echo(json.dumps(summary, indent=1, default=float))
        elif not self.quiet:
            typer.echo(human)

    @property
    def progress(self) -> bool:
        return not self.quiet and not self.json and sys.stderr.isatty()


out = Output()


def _version(value: bool) -> None:
    if value:
        typer.echo(f"tbmpc {__version__}")
        raise typer.Exit()


@app.callback()
def _global(
    quiet: bool = typer.Option(False, "--quiet", "-q", help="Print only errors and warnings."),
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Print more detail and the time the command took."),
    debug: bool = typer.Option(False, "--debug", help="Show tracebacks on errors (and every Python warning)."),
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True, help="Print the version."),
) -> None:
    out.quiet, out.verbose, out.debug = quiet, verbose, debug


def _on_sigterm(signum: int, frame: Any) -> None:
    raise Interrupted(signum)


@contextlib.contextmanager
def sigterm_interrupts() -> Iterator[None]:
    """While a command runs, SIGTERM ends it as Ctrl-C does (:class:`Interrupted`): temporary files
    are removed and worker processes are stopped on the way out (only in the main thread, where
    Python delivers signals; the previous handler is restored)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    try:
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
    except (ValueError, OSError):  # not supported here
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _input_error(err: BaseException) -> str | None:
    """The one line for an error that comes from the input or the machine rather than from a bug
    in tbmpc (exit 2): a write on a full or read-only disk, input nested beyond the parser's stack,
    a number beyond the float range. None for anything else."""
    if is_disk_error(err):
        where = getattr(err, "filename", None) or "a file tbmpc reads or writes"
        full = getattr(err, "errno", None) in (errno.ENOSPC, getattr(errno, "EDQUOT", None), errno.EFBIG)
        return f"{where}: {describe_os_error(err)}" + ("; free space or give another output path" if full else "")  # type: ignore[arg-type]
    if isinstance(err, RecursionError):
        return "an input is nested too deeply to read (e.g. a YAML or JSON document of thousands of levels)"
    if isinstance(err, OverflowError):
        return ("an input holds a number beyond the float range (e.g. a position of 1e300 m); check the inputs "
                "for absurd values")
    return None


def _emit_warnings(caught: list[warnings.WarningMessage]) -> None:
    """Python warnings of a successful command (e.g. numpy's RuntimeWarning), one line each and
    each text once, instead of the two-line 'file:line: Category: text / source line' format."""
    seen: set[str] = set()
    for w in caught:
        text = (str(w.message).strip().splitlines() or [w.category.__name__])[0]
        if text not in seen:
            seen.add(text)
            out.warn(f"{text} ({w.category.__name__})")


def command(fn: Callable[..., Any]) -> Callable[..., Any]:
    """Wrap a command body: user errors become one line and their exit code; a bug
    becomes one line and exit 3 (traceback with --debug). SIGTERM ends a command as
    Ctrl-C does (exit 130, or 143 for SIGTERM). Python warnings raised on the way are
    printed as one ``warning:`` line each when the command succeeds, and dropped when
    it fails (its error line says what went wrong; --debug shows them)."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        start = time.perf_counter()
        caught: list[warnings.WarningMessage] = []
        try:
            with sigterm_interrupts(), warnings.catch_warnings(record=True) as caught:
                if out.debug:
                    warnings.simplefilter("always")
                result = fn(*args, **kwargs)
            _emit_warnings(caught)
            return result
        except typer.Exit:
            _emit_warnings(caught)
            raise
        except TbmpcError as err:
            if out.debug:
                traceback.print_exc()
            typer.echo(f"error: {describe(err)}", err=True)
            raise typer.Exit(err.exit_code) from None
        except Interrupted as err:
            typer.echo("terminated; earlier artifacts are untouched", err=True)
            raise typer.Exit(128 + err.signum) from None
        except KeyboardInterrupt:
            typer.echo("interrupted; earlier artifacts are untouched", err=True)
            raise typer.Exit(130) from None
        except Exception as err:  # an input or machine error (exit 2), else a bug: one line either way
            if out.debug:
                traceback.print_exc()
            line = _input_error(err)
            if line is not None:
                typer.echo(f"error: {line}", err=True)
                raise typer.Exit(2) from None
            typer.echo(
                f"internal error: {type(err).__name__}: {err} (a bug in tbmpc; rerun with --debug for the traceback)",
                err=True,
            )
            raise typer.Exit(INTERNAL_ERROR_EXIT) from None
        finally:
            out.detail(f"tbmpc {command_name(wrapper)} took {time.perf_counter() - start:.2f} s")

    return wrapper


def command_name(callback: Callable[..., Any]) -> str:
    """The name a command was registered under (``sweep-alpha-beta``), never its Python function's."""
    for c in app.registered_commands:
        if c.callback is callback:
            return c.name or c.callback.__name__.removesuffix("_cmd").replace("_", "-")
    return getattr(callback, "__name__", "command").removesuffix("_cmd").replace("_", "-")


def _json_mode(value: bool) -> bool:
    """``--json`` of every command: set when the option is parsed (click calls this with the default too)."""
    out.json = bool(value)
    return value


JSON_OPTION = typer.Option(False, "--json", callback=_json_mode, help="Print a JSON summary on stdout instead of text.")
