"""``smap compute SCENARIO | --robot R --lower .. --upper .. --epsilon E --splits N``."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from smap_core.cli.common import parse_vector
from smap_core.errors import SmapError


def register(sub: argparse._SubParsersAction) -> None:
    from smap_core.engine.criterion_names import DEFAULT_CRITERION, DEFAULT_RANK_CRITERION, NAMES as CRITERIA
    from smap_core.engine.request import UNIT_BUDGET, PruneOptions

    prune = PruneOptions()

    p = sub.add_parser("compute", help="compute a certified S-Map and write it to an HDF5 file")
    p.add_argument("scenario", nargs="?", help="scenario name (planar3, spatial6, spatial6-fine, spatial6-small, spatial6-full, spatial7, spatial7-small) or TOML file")
    p.add_argument("--robot", help="robot preset or spec (default: the scenario's)")
    p.add_argument("--lower", help="search box lower bounds, one per free joint, comma-separated")
    p.add_argument("--upper", help="search box upper bounds")
    p.add_argument("--epsilon", type=float, help="precision: boxes whose widest side is at most this are not bisected [rad]")
    p.add_argument("--splits", type=int, help="N: the search box is first split into 2^N boxes")
    p.add_argument("--search-last", action="store_true", default=None, help="also search the last joint (default: held; the map holds for all its values)")
    p.add_argument("--criterion", choices=sorted(CRITERIA),
                   help=f"regularity criterion (default {DEFAULT_CRITERION}; for a redundant arm, rank J* < 6, {DEFAULT_RANK_CRITERION})")
    p.add_argument("--no-prepass", action="store_true", help="skip the float sign-change pre-pass (no 'proven singular' statuses; rank maps have none anyway)")
    p.add_argument("--out", "-o", help="output map file (default: SCENARIO.h5); never overwrites a file that is not a map")
    p.add_argument("--force", action="store_true", help="I know: replace an existing map file at --out, and run even where the engine estimates over 1e9 boxes evaluated")
    g = p.add_argument_group("heuristic pruning (paper III-D; adds boxes of status 1, the free space stays proven free)")
    g.add_argument("--prune", action="store_true", help="declare small boxes containing a near-singular cloud point singular without bisecting them")
    g.add_argument("--prune-starts", type=int, default=prune.starts, help=f"random configurations drawn for the point cloud (default {prune.starts})")
    g.add_argument("--prune-keep", type=float, default=prune.keep, help=f"fraction of the starts with the lowest |det J*| that is descended (default {prune.keep:g}; square J* only)")
    g.add_argument("--prune-levels", type=int, default=prune.levels, help=f"boxes at most this many bisections above epsilon may be pruned (default {prune.levels})")
    g.add_argument("--prune-volume", type=float, help="explicit volume threshold [rad^d], overrides --prune-levels")
    g.add_argument("--prune-seed", type=int, default=prune.seed, help=f"seed of the random starts (default {prune.seed})")
    g = p.add_argument_group("checkpoints")
    g.add_argument("--checkpoint", help="checkpoint folder (default: OUT.h5.ckpt beside the output)")
    g.add_argument("--no-checkpoint", action="store_true", help="keep results in memory only")
    g.add_argument("--checkpoint-every", type=float, default=60.0, help="seconds between checkpoint writes (default 60)")
    g.add_argument("--resume", action="store_true", help="continue from the checkpoint of an interrupted run (same options)")
    g.add_argument("--keep-checkpoint", action="store_true", help="keep the checkpoint after the map is written")
    g = p.add_argument_group("where it runs (the map is the same on every backend; docs/distributed.md)")
    g.add_argument("--backend", metavar="WHERE", help="process (this process), pool (one worker process per core, the default), "
                                                      "pool:N, dask:N (a local Dask cluster of N workers) or tcp://HOST:PORT (a Dask scheduler)")
    g.add_argument("--workers", type=int, help="N worker processes: --backend pool:N (1: this process)")
    g.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="deprecated spelling of --backend tcp://HOST:PORT")
    g.add_argument("--dask-local", type=int, metavar="N", help="deprecated spelling of --backend dask:N")
    g = p.add_argument_group("search options (docs/conventions.md, 'Computation options')")
    g.add_argument("--task-size", type=int, help="initial boxes per task (default 2^N/16, at least 1 and at most 64)")
    g.add_argument("--attempt-width", type=float, help="try the criterion only on boxes at most this wide, rad (wider ones are bisected untried; default: the scenario's, else all)")
    g.add_argument("--unit-budget", type=int, help=f"boxes a work unit evaluates before its open frontier is split into new units (default {UNIT_BUDGET}; the map does not depend on it)")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def _check_folder(folder: Path, what: str) -> None:
    """``SmapError`` unless a file can be created in ``folder`` (tried, then removed)."""
    import tempfile

    if not folder.is_dir():
        raise SmapError(f"{what} folder does not exist: {folder}")
    try:
        fd, probe = tempfile.mkstemp(prefix=".smap-probe-", dir=folder)
    except OSError as exc:
        raise SmapError(f"cannot write in the {what} folder {folder}: {exc.strerror or exc}") from None
    os.close(fd)
    os.unlink(probe)


def _is_map_file(path: Path) -> bool:
    """Whether ``path`` is an HDF5 file whose ``format`` attribute says smap (unreadable: False)."""
    import h5py

    from smap_core.maps.smap import FORMAT

    try:
        if not h5py.is_hdf5(path):
            return False
        with h5py.File(path, "r") as f:
            fmt = f.attrs.get("format", "")
    except (OSError, RuntimeError, KeyError, ValueError):
        return False
    return (fmt.decode() if isinstance(fmt, bytes) else str(fmt)) == FORMAT


def check_output(out: Path, *, force: bool) -> None:
    """Refuse, before any computing, an output the map could not or should not be written to.

    A file that is not a smap map is never overwritten; an existing map only with ``force``;
    the output folder must exist and be writable.
    """
    if out.is_dir():
        raise SmapError(f"output path is a folder: {out}")
    if out.exists() or out.is_symlink():
        if not _is_map_file(out):
            raise SmapError(f"{out} exists and is not a smap map: it is never overwritten (choose another --out)")
        if not force:
            raise SmapError(f"{out} exists: pass --force to replace it")
    _check_folder(out.parent, "output")


def request_from(args: argparse.Namespace):
    """The ``MapRequest`` of ``smap compute``'s options (the scenario's values where an option is not given)."""
    from smap_core.engine.compute import request_of
    from smap_core.engine.request import PruneOptions

    if args.epsilon is not None and not args.epsilon > 0:
        raise SmapError(f"--epsilon must be positive, got {args.epsilon}")
    prune = None
    if args.prune:
        prune = PruneOptions(starts=args.prune_starts, keep=args.prune_keep, levels=args.prune_levels, volume=args.prune_volume, seed=args.prune_seed)
    return request_of(
        args.scenario, robot=args.robot,
        lower=parse_vector(args.lower, "--lower") if args.lower else None,
        upper=parse_vector(args.upper, "--upper") if args.upper else None,
        epsilon=args.epsilon, initial_splits=args.splits, search_last=args.search_last, criterion=args.criterion,
        prepass=False if args.no_prepass else None, prune=prune, task_size=args.task_size, unit_budget=args.unit_budget,
        attempt_width=args.attempt_width,
    )


def backend_from(args: argparse.Namespace):
    """The ``Backend`` of ``--backend`` or of one of its shorthands (``--workers``, ``--scheduler``, ``--dask-local``)."""
    from smap_core.engine.backend import Backend

    given = [name for name in ("backend", "workers", "scheduler", "dask_local") if getattr(args, name, None) is not None]
    if len(given) > 1:
        raise SmapError(f"give one of --backend, --workers, --scheduler, --dask-local (got --{given[0].replace('_', '-')} and --{given[1].replace('_', '-')})")
    if args.backend is not None:
        return Backend.parse(args.backend)
    return Backend.from_options(workers=args.workers, scheduler=getattr(args, "scheduler", None), dask_local=getattr(args, "dask_local", None))


def run(args: argparse.Namespace) -> int:
    from smap_core.engine.compute import compute_map, default_output

    out = Path(args.out) if args.out else default_output(args.scenario)
    check_output(out, force=args.force)
    if not args.checkpoint_every > 0:  # NaN too
        raise SmapError(f"--checkpoint-every must be positive seconds, got {args.checkpoint_every}")
    from smap_core.engine.checkpoint import default_path
    from smap_core.engine.schedule import MAX_BOXES

    ckpt = None if args.no_checkpoint else (Path(args.checkpoint) if args.checkpoint else default_path(out))
    if args.resume and ckpt is None:
        raise SmapError("--resume needs a checkpoint (drop --no-checkpoint)")
    if ckpt is not None and not ckpt.is_dir():
        _check_folder(ckpt.parent, "checkpoint")
    request = request_from(args)
    backend = backend_from(args)
    bars: list = []  # the progress bar, made at the first report (so bad input prints one line)
    progress = None
    if not args.quiet:
        from tqdm import tqdm

        def progress(p):
            if not bars:
                bars.append(tqdm(total=p.tasks_total, unit="task", desc="smap compute", file=sys.stderr, dynamic_ncols=True))
            bar = bars[0]
            bar.n = p.tasks_done
            eta = f", about {p.remaining_seconds / 60:.0f} min left" if p.remaining_seconds is not None else ""
            bar.set_postfix_str(
                f"boxes evaluated {p.boxes_evaluated:,}, stored {p.boxes_stored:,}, open {p.boxes_open:,}, certified {100 * p.certified_fraction:.2f}%{eta}",
                refresh=False,
            )
            bar.refresh()

    try:
        smap = compute_map(request, backend=backend, progress=progress, checkpoint=ckpt, checkpoint_every=args.checkpoint_every,
                           resume=args.resume, max_boxes=None if args.force else MAX_BOXES)
    except KeyboardInterrupt:
        for bar in bars:
            bar.close()
        saved = f"; finished tasks are saved in {ckpt}: rerun with --resume to continue" if ckpt is not None and ckpt.is_dir() else ""
        print(f"smap: interrupted; nothing written to {out}{saved}", file=sys.stderr)
        return 130
    finally:
        for bar in bars:
            bar.close()
    smap.save(out)
    if ckpt is not None and not args.keep_checkpoint:
        import shutil

        shutil.rmtree(ckpt, ignore_errors=True)
    s = smap.stats
    n_heur = int((smap.status == 1).sum())
    heur = f", {n_heur:,} heuristic" if n_heur else ""
    print(f"wrote {out}: {len(smap):,} boxes ({int((smap.status == 2).sum()):,} proven singular{heur}), "
          f"{s['boxes_evaluated']:,} evaluated, certified {100 * s['certified_fraction']:.2f}% of the volume, "
          f"{s['seconds']:.1f} s on {s['workers']} worker(s), criterion {smap.criterion}")
    return 0
