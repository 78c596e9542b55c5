"""``smap refine MAP --around Q --half-width W --epsilon E --out OUT``: refine a map locally."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from smap_core.cli.common import parse_vector
from smap_core.errors import SmapError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("refine", help="recompute a map finer in the sub-box around a configuration and merge it in")
    p.add_argument("map", help="map file (.h5)")
    p.add_argument("--around", "--q", dest="around", required=True,
                   help="centre configuration, one value per map coordinate, comma-separated")
    p.add_argument("--half-width", type=float, required=True, help="W: the sub-box is [q - W, q + W] on the searched joints [rad]")
    p.add_argument("--epsilon", type=float, required=True, help="the refinement's precision, at most the map's [rad]")
    p.add_argument("--splits", type=int, help="initial splits of the sub-box (default: one per searched joint)")
    p.add_argument("--backend", metavar="WHERE", help="process, pool (the default: one worker process per core), pool:N, dask:N or tcp://HOST:PORT")
    p.add_argument("--workers", type=int, help="N worker processes: --backend pool:N (1: this process)")
    p.add_argument("--out", "-o", required=True, help="output map file (may be MAP itself; an existing file must be a map)")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def _check_out(out: Path) -> None:
    if not out.parent.is_dir():
        raise SmapError(f"output folder does not exist: {out.parent}")
    if out.is_dir():
        raise SmapError(f"output path is a folder: {out}")
    if out.exists() and not _is_map_file(out):
        raise SmapError(f"{out} exists and is not a map file: refusing to overwrite it")


def _is_map_file(path: Path) -> bool:
    """The file's ``format`` attribute says smap (an existing OUT must be a map to be replaced)."""
    import h5py

    try:
        with h5py.File(path, "r") as f:
            fmt = f.attrs.get("format", "")
    except OSError:
        return False
    return (fmt.decode() if isinstance(fmt, bytes) else str(fmt)) == "smap"


def run(args: argparse.Namespace) -> int:
    from smap_core.engine.backend import Backend
    from smap_core.engine.compute import compute_map
    from smap_core.engine.refine import finish_refinement, refine_request
    from smap_core.maps.smap import load_map

    out = Path(args.out)
    _check_out(out)
    if args.workers is not None and args.workers < 1:
        raise SmapError(f"--workers must be at least 1, got {args.workers}")
    if args.workers is not None and args.backend is not None:
        raise SmapError("give one of --backend, --workers")
    backend = Backend.parse(args.backend) if args.backend is not None else Backend.from_options(workers=args.workers)
    if args.splits is not None and not 0 <= args.splits <= 24:
        raise SmapError(f"--splits must be between 0 and 24, got {args.splits}")
    smap = load_map(args.map)
    around = parse_vector(args.around, "--around", smap.n)
    request = refine_request(smap, around, args.half_width, args.epsilon, initial_splits=args.splits, backend=backend)
    bars: list = []
    progress = None
    if not args.quiet:
        from tqdm import tqdm

        def progress(p):
            if not bars:
                bars.append(tqdm(total=p.tasks_total, unit="task", desc="smap refine", file=sys.stderr, dynamic_ncols=True))
            bars[0].n = p.tasks_done
            bars[0].set_postfix_str(f"boxes evaluated {p.boxes_evaluated:,}, stored {p.boxes_stored:,}", refresh=False)
            bars[0].refresh()

    try:
        fine = compute_map(request.map, backend=request.backend, progress=progress)
    except KeyboardInterrupt:
        print(f"smap: interrupted; nothing written to {out}", file=sys.stderr)
        return 130
    finally:
        for bar in bars:
            bar.close()
    merged = finish_refinement(smap, request, fine)
    merged.save(out)
    sub = smap.searched
    box = ", ".join(f"{smap.joints[i]} [{request.lower[i]:.4f}, {request.upper[i]:.4f}]" for i in range(smap.n) if sub[i])
    print(f"wrote {out}: {len(merged):,} boxes ({len(smap):,} before); {len(fine):,} boxes at epsilon "
          f"{request.epsilon:g} rad in {fine.stats.get('seconds', float('nan')):.1f} s over {box}")
    return 0
