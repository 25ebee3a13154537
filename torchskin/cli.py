"""torchskin: measure skin and other layered materials through physics.

Fits analytic light-scattering models (the Ragheb–Hancock layered model and its
absorptive extension, Oren–Nayar, Jensen, Lambert) to measured reflectance. Data
sets are found with --data or in $TORCHSKIN_DATA/<set> (e.g. $TORCHSKIN_DATA/curet).
"""
from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
import threading

from . import __version__
from .errors import InputError

# one line per command module (``register(subparsers) -> parser``, ``run(args) -> int``)
COMMANDS = [
    "torchskin.commands.plot_model",
    "torchskin.commands.fit_brdf",
    "torchskin.commands.compare_curet",
    "torchskin.commands.align",
    "torchskin.commands.fit_maps",
    "torchskin.commands.age_study",
    "torchskin.commands.sweep",
    "torchskin.commands.train",
    "torchskin.commands.predict",
    "torchskin.commands.config",
]

EXIT_BAD_INPUT = 2


class HelpFormatter(argparse.HelpFormatter):
    """Wraps descriptions paragraph by paragraph and appends ``(default: …)`` unless the help already says it."""

    def _fill_text(self, text, width, indent):
        paragraphs = [p for p in text.strip().split("\n\n") if p.strip()]
        return "\n\n".join(super(HelpFormatter, self)._fill_text(p, width, indent) for p in paragraphs)

    def _get_help_string(self, action):
        text = action.help or ""
        if "default" in text.lower() or action.default in (None, False, argparse.SUPPRESS) or not action.option_strings:
            return text
        return f"{text} (default: %(default)s)"


class _Parser(argparse.ArgumentParser):
    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message):
        """One line (``prog: error: message``) and exit 2; ``--help`` shows the usage."""
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {' '.join(message.split())}\n")


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected at least 1, got {value}")
    return value


def _add_common(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("common options")
    group.add_argument("--quiet", action="store_true",
                       help="no progress bars (they are shown by default only when stderr is a terminal)")
    group.add_argument("--threads", type=_positive_int, default=None, metavar="N",
                       help="torch intra-op threads (default: torch's own choice, one per core; beside other busy "
                            "processes 1 can be much faster: docs/results.md, Threads)")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="torchskin", epilog="Run 'torchskin COMMAND --help' for the options of a command.")
    parser.add_argument("--version", action="version", version=f"torchskin {__version__}")
    sub = parser.add_subparsers(title="commands", dest="command", required=True, metavar="COMMAND",
                                parser_class=_Parser)
    for name in COMMANDS:
        module = importlib.import_module(name)
        command = module.register(sub)
        _add_common(command)
        command.set_defaults(_run=module.run)
    # the description names every registered command (each with its own help line below)
    names = list(sub.choices)
    parser.description = (f"{__doc__.strip()}\n\nCommands: {', '.join(names[:-1])} and {names[-1]}; "
                           f"what each does is listed below.")
    return parser


def _message(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.filename is not None and exc.strerror:
        target = f"{exc.filename} -> {exc.filename2}" if exc.filename2 else exc.filename
        return f"{target}: {exc.strerror}"
    return " ".join(str(exc).split()) or type(exc).__name__


class _Signals:
    """SIGINT and SIGTERM raise ``KeyboardInterrupt``, so every atomic write in progress cleans up
    after itself; the first one received makes both ignored, so that no second one breaks into the
    clean-up the first started or changes the exit status.

    ``program``: this process exits when the command returns; after a signal both stay ignored
    until it has (the interpreter's own shutdown can take longer than a second Ctrl-C takes to come).
    Else the previous handlers come back on exit."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self, *, program: bool):
        self.received: int | None = None
        self.program = program
        self._previous: dict[int, object] = {}

    def _stop(self, signum, frame):
        self.received = signum
        for sig in self.SIGNALS:
            signal.signal(sig, signal.SIG_IGN)
        raise KeyboardInterrupt

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            self._previous = {sig: signal.signal(sig, self._stop) for sig in self.SIGNALS}
        return self

    def __exit__(self, *exc):
        if self.received is not None and self.program:
            return
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


def main(argv=None, parser: argparse.ArgumentParser | None = None) -> int:
    """Run one command; exit status 0 on success, 2 for bad input, 128 + signal when interrupted.

    Bad input is an :class:`~torchskin.errors.InputError` or an :class:`OSError` about a path
    (no such file, a folder where a file was expected, no permission): one line on stderr.
    Any other exception is a failure of the program and propagates with its traceback (the
    interpreter exits with status 1).

    ``parser`` (default :func:`build_parser`'s) lets a script change a command's defaults. Without
    ``argv`` (the command line of the process: the ``torchskin`` program) a SIGINT or SIGTERM leaves
    both signals ignored until the process exits, so that its status is 128 + the first one however
    many follow; with ``argv`` the previous handlers are restored.
    """
    prefix = "torchskin"
    # a path with undecodable bytes (a surrogate in its str) must not crash the message naming it
    for stream in (sys.stdout, sys.stderr):
        if hasattr(stream, "reconfigure"):
            stream.reconfigure(errors="backslashreplace")
    # the figures are written to files: no display needed (a user's MPLBACKEND still wins)
    os.environ.setdefault("MPLBACKEND", "Agg")
    with _Signals(program=argv is None) as signals:
        try:
            args = (parser or build_parser()).parse_args(argv)
            prefix = f"torchskin {args.command}"
            import torch

            if args.threads is not None:
                torch.set_num_threads(args.threads)
            args.progress = not args.quiet and sys.stderr.isatty()
            return args._run(args)
        except KeyboardInterrupt as exc:
            received = signals.received or signal.SIGINT
            name = signal.Signals(received).name
            print(f"{prefix}: interrupted ({name}); nothing more was written", file=sys.stderr)
            for note in getattr(exc, "__notes__", ()):
                print(f"{prefix}: {note}", file=sys.stderr)
            return 128 + received
        except (OSError, InputError) as exc:
            print(f"{prefix}: error: {_message(exc)}", file=sys.stderr)
            return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
