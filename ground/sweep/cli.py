"""The sweep's command line: `python -m ground.sweep SPEC.toml --out DIR` (scripts/sweep.py)."""

from __future__ import annotations

import argparse
import logging
import signal
import sys
from pathlib import Path

from cloudtrack.scenario import ScenarioError
from ground.sweep.spec import SweepSpecError, load_spec

EXIT_INTERRUPTED = 130


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m ground.sweep",
        description="Draw worlds from a sweep spec and fly each in the offline simulation on Dask; "
        "writes DIR/runs.csv (one row per run), DIR/summary.json, DIR/sweep.png, DIR/worst.png "
        "and every world's scenario file in DIR/worlds/.",
    )
    ap.add_argument("spec", type=Path, help="sweep spec TOML, e.g. scripts/sweeps/robustness.toml")
    ap.add_argument("--out", type=Path, required=True, help="output folder")
    ap.add_argument("--count", type=int, default=None, help="number of worlds (default: the spec's)")
    ap.add_argument("--seed", type=int, default=None, help="seed of the draws (default: the spec's)")
    ap.add_argument("--workers", type=int, default=None,
                    help="worker processes of the embedded cluster (default: one per core)")
    ap.add_argument("--scheduler", default=None, metavar="tcp://HOST:8786",
                    help="use a running Dask scheduler instead of an embedded cluster")
    ap.add_argument("--worst", type=int, default=6, help="Fig. 4 thumbnails of this many worst runs")
    ap.add_argument("-q", "--quiet", action="store_true", help="no progress bar, warnings only")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING if args.quiet else logging.INFO,
                        format="%(asctime)s %(name)s %(message)s", datefmt="%H:%M:%S")
    for name, value, least in (("--count", args.count, 1), ("--seed", args.seed, 0),
                               ("--workers", args.workers, 1), ("--worst", args.worst, 0)):
        if value is not None and value < least:
            ap.error(f"{name} must be >= {least}, got {value}")
    try:
        spec = load_spec(args.spec)
    except (SweepSpecError, ScenarioError) as exc:
        print(f"error: sweep spec {args.spec}: {exc}", file=sys.stderr)
        return 2

    import distributed  # noqa: F401  (dask sets its loggers' levels when imported)

    from ground.sweep.run import SweepOptions, run_sweep  # dask and the simulation after the checks

    logging.getLogger("distributed").setLevel(logging.WARNING)  # its INFO is every comm event

    signal.signal(signal.SIGTERM, _interrupt)  # a batch system's stop: as Ctrl-C, keep what finished
    opts = SweepOptions(out=args.out, count=args.count, seed=args.seed, workers=args.workers,
                        scheduler=args.scheduler, worst=args.worst, progress=not args.quiet)
    try:
        summary = run_sweep(spec, opts)
    except SweepSpecError as exc:
        print(f"error: sweep spec {args.spec}: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        if args.scheduler is None:
            raise
        print(f"error: Dask scheduler {args.scheduler}: {exc}", file=sys.stderr)
        return 3
    rate = summary["success_rate"]
    lo, hi = summary["success_rate_95ci"]
    print(f"{summary['runs']}/{summary['requested']} runs in {summary['wall_time_s']:.0f} s on "
          f"{summary['workers']} workers: {summary['succeeded']} succeeded"
          + ("" if rate is None else f" ({rate:.0%}, 95 % CI {lo:.0%}-{hi:.0%})")
          + f", {summary['fell_short'] - summary['raised']} fell short, {summary['raised']} raised; "
          f"{summary['redraws']} worlds redrawn")
    h, h_ok = summary["holdable_runs"], summary["holdable_succeeded"]
    if h != summary["runs"]:
        h_lo, h_hi = summary["holdable_success_rate_95ci"]
        print(f"{summary['runs'] - h} worlds have a maximum whose holding circle a neighbour crosses "
              f"({summary['maxima_crossed']} maxima; ground/sweep/holdable.py); of the other {h}, "
              f"{h_ok} succeeded" + (f" ({h_ok / h:.0%}, 95 % CI {h_lo:.0%}-{h_hi:.0%})" if h else ""))
    print(f"table: {args.out / 'runs.csv'}\nsummary: {args.out / 'summary.json'}")
    if summary["interrupted"]:
        print("interrupted: the table holds the runs that finished", file=sys.stderr)
        return EXIT_INTERRUPTED
    return 0


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt
