"""The ``smap`` command line: one module per subcommand, each with ``register(subparsers)``.

Errors are one line on stderr (``smap: error: ...``) with exit status 2; Ctrl-C exits
with status 130 and says so. Warnings are one line each (``smap: warning: ...``), each
message printed once.  Each subcommand module defines ``register(subparsers)``,
which adds its parser and sets ``func`` to a handler ``(args) -> int``.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import warnings

from smap_core.errors import SmapError

# Subcommand modules, in the order ``smap --help`` lists them.
_COMMANDS = ("info", "compute", "query", "segment", "certify", "plan", "figure", "refine", "warm")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # argparse's own errors: one line, status 2
        self.exit(2, f"smap: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="smap", description="Certified singularity maps of free-floating space robots.")
    from smap_core._version import __version__

    parser.add_argument("--version", action="version", version=f"smap {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name in _COMMANDS:
        importlib.import_module(f"smap_core.cli.{name}").register(sub)
    return parser


_SHOWN: set[str] = set()
"""Warning texts already printed by this process (a library's own "always" or "default"
filter would otherwise repeat one from each call site)."""


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """One line per warning, once, without the source line that Python's default format adds."""
    text = str(message).splitlines()[0] if str(message) else category.__name__
    if text in _SHOWN:
        return
    _SHOWN.add(text)
    try:
        print(f"smap: warning: {text}", file=sys.stderr if file is None else file)
    except (OSError, ValueError):  # stderr closed
        pass


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    with warnings.catch_warnings():
        # The same message from several call sites is printed once; appended, so that -W
        # options and the libraries' own filters still take precedence.
        warnings.filterwarnings("once", append=True)
        warnings.showwarning = _show_warning
        return _run(args)


def entry() -> None:
    """The ``smap`` program (the console script and ``python -m smap_core.cli``): :func:`main`,
    then the process ends.

    Once ``main`` has returned, the exit handlers run and the standard streams are flushed,
    and where no other thread than daemons is left the process ends there, without the
    interpreter's teardown: after a computation that teardown (freeing the compiled
    kernels' code and every module) takes about 0.3 s, which the user would wait for with
    nothing left to do (planar3's whole command: 3.45 s instead of 3.71). ``main`` itself,
    as tests and scripts call it, returns as usual; an exception leaves the usual way.
    """
    import atexit
    import os
    import threading

    rc = main()
    others = [t for t in threading.enumerate() if t is not threading.main_thread() and not t.daemon]
    run_exit_handlers = getattr(atexit, "_run_exitfuncs", None)
    if others or run_exit_handlers is None:
        sys.exit(rc)
    run_exit_handlers()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # closed, or a pipe whose reader left
            pass
    os._exit(rc)


def _run(args: argparse.Namespace) -> int:
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("smap: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into a closed reader (e.g. `| head`): not an error
        sys.stderr.close()
        return 0
    except (SmapError, FileNotFoundError, IsADirectoryError, PermissionError) as exc:
        message = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"smap: error: {message}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
