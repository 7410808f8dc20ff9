#!/usr/bin/env python3
"""A scenario flown offline from random starts: each UAV within --radius of its own start in the
scenario (uniform in the disc, at its altitude; starts at least 2 r_o apart, as the sweep's
worlds), a uniform random heading, for --duration s; per run the sweep's result columns
(ground.sweep.outcome), the closest pair at the physics rate among them.

The robustness sweep (scripts/sweep.py) draws whole worlds; this keeps one world and varies only
where the UAVs start (the safety issue's "paper.toml from 20 random starts"). Each start is a
scenario file of its own, DIR/worlds/start-NN.toml, that replays exactly:

    .venv/bin/python scripts/random_starts.py scripts/scenarios/paper.toml --out runs/starts
    .venv/bin/python -m ground.offline runs/starts/worlds/start-07.toml --out runs/s7

Writes DIR/runs.csv (a row per run as it finishes) and prints the closest pair of all.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import tomllib
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import fields
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
import tomli_w  # noqa: E402

from cloudtrack.scenario import load_scenario  # noqa: E402
from ground.sweep.outcome import Outcome, fly_world  # noqa: E402

COLUMNS = ["scenario"] + [f.name for f in fields(Outcome) if f.name != "record"]
PLACEMENT_TRIES = 1000


def draw_starts(data: dict, rng: np.random.Generator, radius_m: float, min_apart_m: float) -> dict:
    """The scenario's table `data` with each [[uav]] moved within radius_m and turned at random."""
    placed: list[np.ndarray] = []
    for uav in data["uav"]:
        home = np.asarray(uav["start_position"], dtype=float)
        for _ in range(PLACEMENT_TRIES):
            r, b = radius_m * math.sqrt(rng.uniform()), rng.uniform(0.0, 2.0 * math.pi)
            p = home + [r * math.cos(b), r * math.sin(b), 0.0]
            if all(np.linalg.norm(p - q) >= min_apart_m for q in placed):
                break
        else:
            raise SystemExit(f"error: no start {min_apart_m:g} m from the others within {radius_m:g} m")
        placed.append(p)
        uav["start_position"] = [round(float(x), 2) for x in p]
        uav["start_heading_deg"] = round(float(rng.uniform(0.0, 360.0)), 2)
    return data


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scenario", type=Path, help="the base scenario, e.g. scripts/scenarios/paper.toml")
    ap.add_argument("--out", type=Path, required=True, help="output folder")
    ap.add_argument("--count", type=int, default=20, help="number of starts (default %(default)s)")
    ap.add_argument("--radius", type=float, default=100.0, help="m from each UAV's own start (default %(default)s)")
    ap.add_argument("--duration", type=float, default=700.0, help="sim s per run (default %(default)s)")
    ap.add_argument("--seed", type=int, default=1, help="seed of the draws (default %(default)s)")
    ap.add_argument("--workers", type=int, default=1, help="processes (default %(default)s)")
    args = ap.parse_args(argv)
    if args.count < 1 or not args.radius >= 0 or not args.duration > 0 or args.workers < 1:
        ap.error("--count, --workers >= 1, --radius >= 0, --duration > 0")
    base_text = args.scenario.read_text()
    base = load_scenario(args.scenario)
    min_apart = 2.0 * float(base.avoidance.r_o)
    worlds = args.out / "worlds"
    worlds.mkdir(parents=True, exist_ok=True)
    jobs = []
    for i in range(args.count):
        rng = np.random.default_rng([args.seed, i])
        data = draw_starts(tomllib.loads(base_text), rng, args.radius, min_apart)
        data["run"]["duration_s"] = float(args.duration)
        header = (f"# {args.scenario.name} from random start {i} (seed {args.seed}): each UAV within "
                  f"{args.radius:g} m of its own start, a random heading, {args.duration:g} s\n")
        path = worlds / f"start-{i:02d}.toml"
        text = header + tomli_w.dumps(data)
        path.write_text(text)
        load_scenario(path)  # refused here, not on a worker
        jobs.append((i, text, str(path)))
    worst: tuple[float, str, str, float] = (math.inf, "", "", math.nan)
    with open(args.out / "runs.csv", "w", newline="") as f, ProcessPoolExecutor(args.workers) as pool:
        table = csv.DictWriter(f, fieldnames=COLUMNS)
        table.writeheader()
        futures = {pool.submit(fly_world, *job): job[2] for job in jobs}
        for done, fut in enumerate(as_completed(futures), 1):
            o = fut.result()
            table.writerow({"scenario": futures[fut], **o.columns()})
            f.flush()
            print(f"[{done}/{args.count}] {Path(futures[fut]).name}: closest pair {o.min_separation_physics_m:.2f} m "
                  f"(UAVs {o.min_separation_physics_pair} at {o.min_separation_physics_t_s:.1f} s), "
                  f"filter active {o.safety_active_ticks} ticks, unsafe {o.unsafe_events}, "
                  f"maxima held {o.maxima_held}{', ' + o.error if o.error else ''}", flush=True)
            if o.min_separation_physics_m < worst[0]:
                worst = (o.min_separation_physics_m, futures[fut], o.min_separation_physics_pair,
                         o.min_separation_physics_t_s)
    print(f"closest pair over {args.count} starts: {worst[0]:.2f} m, UAVs {worst[2]} at {worst[3]:.1f} s "
          f"in {worst[1]} (physics rate)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
