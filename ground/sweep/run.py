"""Running a sweep on Dask: draw the worlds, fly them on the workers, write the table as runs
finish, then summary.json and the plots.

By default an embedded dask.distributed LocalCluster with one single-threaded worker process
per core; `scheduler="tcp://HOST:8786"` uses a running cluster instead (its workers need this
project installed: they import ground.sweep.outcome.fly_world). The task gets the scenario's
text, so workers share no files with the client. Ctrl-C cancels what has not finished and keeps
everything that has: the table, the summary (marked interrupted) and the plots.
"""

from __future__ import annotations

import logging
import math
import os
import signal
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

from ground.report.record import RunRecord
from ground.sweep.outcome import failed_outcome, fly_world
from ground.sweep.plots import SWEEP_PLOT_FILE, WORST_PLOT_FILE, plot_sweep, plot_worst, worst_first
from ground.sweep.spec import SweepSpec
from ground.sweep.table import TABLE_FILE, TableWriter, row, sweep_summary, write_summary
from ground.sweep.worlds import World, WorldDrawer

log = logging.getLogger("ground.sweep")

WORLDS_DIR = "worlds"
CONNECT_TIMEOUT_S = 10.0
"""How long to wait for a --scheduler to answer."""


@dataclass(frozen=True)
class SweepOptions:
    out: Path
    count: int | None = None
    """None: the spec's."""
    seed: int | None = None
    """None: the spec's."""
    workers: int | None = None
    """Embedded cluster's worker processes; None: one per core."""
    scheduler: str | None = None
    """Address of a running Dask scheduler; None: an embedded LocalCluster."""
    worst: int = 6
    """How many of the worst runs get a Fig. 4 thumbnail."""
    progress: bool = True


@contextmanager
def dask_client(scheduler: str | None, workers: int | None) -> Iterator[Any]:
    from dask.distributed import Client, LocalCluster

    if scheduler is not None:
        with Client(scheduler, timeout=CONNECT_TIMEOUT_S) as client:
            yield client
        return
    # the workers' own logs only above ERROR: a run's failure comes back as its future's
    # exception (and into the table), while at a Ctrl-C the workers' heartbeats to the closing
    # scheduler fail and dask logs each with a traceback at ERROR
    with LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1,
                      processes=True, dashboard_address=":0", silence_logs=logging.CRITICAL) as cluster, \
            Client(cluster) as client:
        client.run(_ignore_sigint)  # Ctrl-C reaches the whole process group: the client answers it
        yield client


def _ignore_sigint() -> None:
    """On an embedded cluster's worker: leave Ctrl-C to the client, which cancels and closes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def draw_worlds(drawer: WorldDrawer, count: int, seed: int,
                worlds_dir: Path) -> list[tuple[World, Path]]:
    """Draw and write every world's scenario file (DIR/worlds/world-NNNN.toml)."""
    worlds_dir.mkdir(parents=True, exist_ok=True)
    drawn = []
    for i in range(count):
        world = drawer.draw(i, seed)
        path = worlds_dir / f"world-{i:04d}.toml"
        path.write_text(world.toml_text)
        drawn.append((world, path))
    return drawn


def run_sweep(spec: SweepSpec, opts: SweepOptions) -> dict[str, Any]:
    """Run the sweep; returns summary.json's content."""
    from dask.distributed import as_completed
    from tqdm import tqdm

    count = spec.count if opts.count is None else opts.count
    seed = spec.seed if opts.seed is None else opts.seed
    out = opts.out
    out.mkdir(parents=True, exist_ok=True)
    wall0 = time.perf_counter()
    drawer = WorldDrawer(spec)
    drawn = draw_worlds(drawer, count, seed, out / WORLDS_DIR)
    params = {w.params.world: (w.params, p) for w, p in drawn}
    log.info("%d worlds drawn (%d redraws) into %s", count,
             sum(w.params.redraws for w, _ in drawn), out / WORLDS_DIR)

    rows: list[dict[str, Any]] = []
    worst: list[tuple[dict[str, Any], RunRecord]] = []
    interrupted = False
    table = TableWriter(out / TABLE_FILE)
    with dask_client(opts.scheduler, opts.workers) as client:
        n_workers = len(client.scheduler_info()["workers"])
        futures = [client.submit(fly_world, w.params.world, w.toml_text, str(p), pure=False)
                   for w, p in drawn]
        world_of = {f.key: w.params.world for f, (w, _) in zip(futures, drawn)}
        bar = tqdm(total=count, unit="run", disable=not opts.progress, dynamic_ncols=True)
        try:
            for fut in as_completed(futures):
                try:
                    outcome = fut.result()
                except Exception as exc:  # the worker died under it (e.g. KilledWorker)
                    outcome = failed_outcome(world_of[fut.key], f"{type(exc).__name__}: {exc}",
                                             math.nan)
                wp, path = params[outcome.world]
                r = row(wp, str(path), outcome)
                table.write(r)
                rows.append(r)
                if not outcome.success and outcome.record is not None:
                    worst = _keep_worst(worst + [(r, outcome.record)], opts.worst)
                bar.set_postfix_str(_counts(rows), refresh=False)
                bar.update(1)
        except KeyboardInterrupt:
            interrupted = True
            log.warning("interrupted: cancelling the runs not finished, keeping %d", len(rows))
            client.cancel(futures)
        finally:
            bar.close()
            table.close()

    rows.sort(key=lambda r: r["world"])
    ordered = TableWriter(out / (TABLE_FILE + ".part"))  # once more, in world order
    for r in rows:
        ordered.write(r)
    ordered.close()
    ordered.path.replace(out / TABLE_FILE)
    summary = sweep_summary(rows, count, interrupted, time.perf_counter() - wall0, n_workers,
                            str(spec.path), seed)
    write_summary(summary, out)
    if rows:
        plot_sweep(rows, drawer.base.avoidance.r_o, out / SWEEP_PLOT_FILE)
    if worst:
        plot_worst(worst, out / WORST_PLOT_FILE)
    return summary


def _keep_worst(runs: list[tuple[dict[str, Any], RunRecord]],
                k: int) -> list[tuple[dict[str, Any], RunRecord]]:
    order = worst_first([r for r, _ in runs])
    by_world = {r["world"]: (r, rec) for r, rec in runs}
    return [by_world[r["world"]] for r in order[:k]]


def _counts(rows: list[dict[str, Any]]) -> str:
    ok = sum(bool(r["success"]) for r in rows)
    raised = sum(bool(r["error"]) for r in rows)
    return f"ok {ok}, short {len(rows) - ok - raised}, raised {raised}"
