"""The sweep's table (runs.csv, one row per run, written as runs finish) and summary.json.

A row is the world's parameters (worlds.WorldParams), its scenario file, and the run's result
(outcome.Outcome). Rows are appended and flushed one by one, so an interrupted sweep keeps
every run that finished. NaN is written as "nan" (Python's float() reads it back).
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import asdict, fields
from pathlib import Path
from typing import Any, TextIO

from ground.sweep.outcome import RADIUS_TOLERANCE, Outcome
from ground.sweep.worlds import WorldParams

TABLE_FILE = "runs.csv"
SUMMARY_FILE = "summary.json"
WILSON_Z = 1.959964
"""95 % two-sided normal quantile."""

COLUMNS = (
    [f.name for f in fields(WorldParams)]
    + ["scenario"]
    + [f.name for f in fields(Outcome) if f.name not in ("world", "record")]
)


def row(params: WorldParams, scenario: str, outcome: Outcome) -> dict[str, Any]:
    r = {**asdict(params), "scenario": scenario, **outcome.columns()}
    return {k: r[k] for k in COLUMNS}


class TableWriter:
    """Appends rows to DIR/runs.csv, flushing each one."""

    def __init__(self, path: Path):
        self.path = path
        self._file: TextIO = path.open("w", newline="")
        self._csv = csv.DictWriter(self._file, fieldnames=COLUMNS)
        self._csv.writeheader()
        self._file.flush()

    def write(self, r: dict[str, Any]) -> None:
        self._csv.writerow(r)
        self._file.flush()

    def close(self) -> None:
        self._file.close()


def read_table(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def wilson_interval(successes: int, n: int, z: float = WILSON_Z) -> tuple[float, float]:
    """Wilson's score interval for a binomial proportion; (0, 1) when n = 0."""
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z / denom * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    lo = 0.0 if successes == 0 else max(0.0, centre - half)
    hi = 1.0 if successes == n else min(1.0, centre + half)
    return lo, hi


def sweep_summary(rows: list[dict[str, Any]], requested: int, interrupted: bool,
                  wall_time_s: float, workers: int, spec: str, seed: int) -> dict[str, Any]:
    """summary.json: success rate with its 95 % Wilson interval, counts, the failing worlds;
    the same rate over the holdable worlds alone (no maximum crossed, ground.sweep.holdable),
    beside it: the law's own domain. The verdict of a world is the same either way."""
    n = len(rows)
    ok = sum(bool(r["success"]) for r in rows)
    lo, hi = wilson_interval(ok, n)
    errors = [r for r in rows if r["error"]]
    holdable = [r for r in rows if not _n_indices(r["maxima_crossed"])]
    ok_holdable = sum(bool(r["success"]) for r in holdable)
    short = sorted((r for r in rows if not r["success"]), key=lambda r: r["world"])
    return {
        "spec": spec,
        "seed": seed,
        "requested": requested,
        "runs": n,
        "interrupted": interrupted,
        "succeeded": ok,
        "fell_short": n - ok,
        "raised": len(errors),
        "success_rate": ok / n if n else None,
        "success_rate_95ci": [lo, hi],
        "success_rule": ("every maximum held by a distinct UAV (M <= N), mean holding radius "
                         f"within {RADIUS_TOLERANCE:.0%} of r_d"),
        "redraws": sum(int(r["redraws"]) for r in rows),
        "maxima": sum(int(r["n_maxima"]) for r in rows),
        "maxima_held": sum(int(r["maxima_held"]) for r in rows),
        "maxima_crossed": sum(_n_indices(r["maxima_crossed"]) for r in rows),
        "holdable_runs": len(holdable),
        "holdable_succeeded": ok_holdable,
        "holdable_success_rate": ok_holdable / len(holdable) if holdable else None,
        "holdable_success_rate_95ci": list(wilson_interval(ok_holdable, len(holdable))),
        "sim_time_s": _finite_sum(r["sim_time_s"] for r in rows),
        "run_wall_time_s": _finite_sum(r["wall_time_s"] for r in rows),
        "wall_time_s": wall_time_s,
        "workers": workers,
        "fell_short_worlds": [r["scenario"] for r in short],
        "raised_worlds": [{"scenario": r["scenario"], "error": r["error"]} for r in errors],
    }


def write_summary(summary: dict[str, Any], out: Path) -> Path:
    path = out / SUMMARY_FILE
    path.write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")
    return path


def _n_indices(joined: str) -> int:
    """How many indices a ';'-separated column lists ('' for none)."""
    return len(str(joined).split(";")) if str(joined) else 0


def _finite_sum(values) -> float:
    return float(sum(v for v in values if math.isfinite(v)))
