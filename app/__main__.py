"""``smap-explorer`` / ``python -m app``: serve the explorer in the browser.

Bad input (a missing, foreign or damaged map file, a map computed for another robot, a
port outside 1..65535 or in use) prints one line ``smap-explorer: error: ...`` on stderr
and exits with status 2 before the server starts.
"""

from __future__ import annotations

import argparse
import errno
import sys
import time

from app.logic.maps import default_map_path, prepare
from app.review.cli import main as review_main
from app.server import Explorer, check_port
from smap_core.errors import SmapError

__all__ = ["build_parser", "main"]


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # argparse's own errors: one line, status 2
        self.exit(2, f"smap-explorer: error: {message}\n")


def _port(text: str) -> int:
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"port must be an integer, got {text!r}") from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"port must be in 1..65535 (or 0 for a free one), got {port}")
    return port


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="smap-explorer", description="Browse certified singularity maps in the browser.")
    p.add_argument("--map", default=None,
                   help=f"map file (default: {default_map_path()}, the whole robot's; with --robot alone: no map)")
    p.add_argument("--robot", default=None,
                   help="robot preset or spec TOML (default: the map's robot); without --map the explorer starts "
                        "with no map and certifies the readout on demand")
    p.add_argument("--host", default="0.0.0.0", help="interface to listen on (default: %(default)s)")
    p.add_argument("--port", type=_port, default=8080, help="port (default: %(default)s; 0 picks a free one)")
    p.add_argument("--visual-meshes", action="store_true",
                   help="draw the arm's visual meshes (about 135k triangles) instead of its collision meshes")
    return p


def _fail(message: str) -> int:
    print(f"smap-explorer: error: {message.splitlines()[0] if message else 'failed'}", file=sys.stderr)
    return 2


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["review"]:  # smap-explorer review MAP --out DIR: the static review folder (app/review/)
        return review_main(argv[1:])
    args = build_parser().parse_args(argv)

    def listen_error(exc: OSError) -> int:
        reason = "the port is in use" if exc.errno == errno.EADDRINUSE else (exc.strerror or str(exc))
        return _fail(f"cannot listen on {args.host}:{args.port}: {reason}")

    try:
        check_port(args.host, args.port)  # before the map is read: a busy port fails at once
        map_path = args.map if args.map is not None else (None if args.robot else str(default_map_path()))
        entry, robot = prepare(map_path, args.robot)
        explorer = Explorer(entry, robot, host=args.host, port=args.port, visual=args.visual_meshes)
    except SmapError as exc:
        return _fail(str(exc))
    except OSError as exc:
        return listen_error(exc)
    what = "no map" if entry.placeholder else f"{entry.name} ({len(entry.smap):,} boxes)"
    print(f"smap-explorer: {what}, robot {robot.source}, at {explorer.url}", flush=True)
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        pass
    finally:
        explorer.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
