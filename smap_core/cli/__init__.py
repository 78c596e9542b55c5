"""The ``smap`` command line: one module per subcommand, each with ``register(subparsers)``.

Errors are one line on stderr (``smap: error: ...``) with exit status 2; Ctrl-C exits
with status 130 and says so.  Each subcommand module defines ``register(subparsers)``,
which adds its parser and sets ``func`` to a handler ``(args) -> int``.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from smap_core.errors import SmapError

# Subcommand modules, in the order ``smap --help`` lists them.
_COMMANDS = ("info", "compute", "query", "segment", "plan", "figure", "refine")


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


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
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
