#!/usr/bin/env python3
"""Benchmark of the offline simulation against the code of a base commit, in the same run.

The base commit's tree is unpacked (`git archive`) into a cache folder and each variant runs in
its own subprocess, with its own tree first on sys.path, so that both import their own code.
The two take turns, run by run, so that a change in the machine's load falls on both alike;
per scenario the minimum wall time over the runs is kept. Printed: the real-time factor (sim
seconds per wall second) of each, their ratio, the simulation's CPU time (process time: on a
loaded machine the steadier figure) and its ratio, and missions per hour on one core (the
scenario's full duration at that real-time factor). Then, with `--workers K` (default: one per
CPU; 0: skip), missions per hour on this machine: K runs of each variant at once, in turns,
the slowest one's simulation wall time giving K x 3600 / (wall x duration / sim seconds). Numbers depend on the
machine and its load (printed): compare the ratios, not the times.

Both variants must fly the same positions: bit-identical (a digest of every recorded position),
or every recorded position within POSITION_TOL_M (the tolerance of
tests/ground/offline/test_same_results_as_before.py, where the order of the arithmetic changed);
if they do not, the run stops with VariantsDiffer.

    .venv/bin/python scripts/bench_sweep.py [--base REV] [--sim-seconds S] [--runs K] [--workers K] [SCENARIO ...]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scripts" / "scenarios"
DEFAULT_SCENARIOS = (SCENARIOS / "paper.toml", SCENARIOS / "paper-measured.toml")
DEFAULT_BASE = "73e747f"
"""The branch point of the second pass at the offline simulation's speed (issue 9)."""
CACHE = Path(tempfile.gettempdir()) / "cloudtrack-bench-base"
POSITION_TOL_M = 1e-9
"""Recorded positions of two variants may differ by this much (a reordered sum, never a law)."""

CHILD = r"""
import hashlib, json, sys, time
sys.path.insert(0, sys.argv[1])
import numpy as np
from cloudtrack.scenario import load_scenario
from ground.offline.simulation import simulate
import ground.offline.simulation as sim_module
scenario = load_scenario(sys.argv[2]).with_duration(float(sys.argv[3]))
t0, c0 = time.perf_counter(), time.process_time()
run = simulate(scenario)
wall, cpu = time.perf_counter() - t0, time.process_time() - c0
pos = np.ascontiguousarray(run.record.pos_ned_m)
np.save(sys.argv[4], pos)
print(json.dumps({"wall_s": wall, "cpu_s": cpu, "digest": hashlib.sha256(pos.tobytes()).hexdigest(),
                  "module": sim_module.__file__}))
"""


class VariantsDiffer(RuntimeError):
    """The base and the current code flew different positions: the speed-up changed the results."""


class Positions:
    """The positions every run of one scenario flew, against the first run's."""

    def __init__(self, scenario: str) -> None:
        self.scenario = scenario
        self.first: dict | None = None
        self.max_diff_m = 0.0

    def add(self, result: dict) -> None:
        if self.first is None:
            self.first = result
        elif result["digest"] != self.first["digest"]:
            a, b = self.first["pos_ned_m"], result["pos_ned_m"]
            diff = float(np.max(np.abs(a - b))) if a.shape == b.shape else float("inf")
            if not diff <= POSITION_TOL_M:
                raise VariantsDiffer(f"{self.scenario}: runs fly positions {diff:.3g} m apart (> {POSITION_TOL_M:g} m)")
            self.max_diff_m = max(self.max_diff_m, diff)

    def same(self) -> str:
        return "yes" if self.max_diff_m == 0.0 else f"to {self.max_diff_m:.1e} m"


def base_tree(rev: str) -> Path:
    """The base commit's files, unpacked once per commit."""
    sha = subprocess.run(["git", "-C", str(ROOT), "rev-parse", rev], check=True, capture_output=True,
                         text=True).stdout.strip()
    tree = CACHE / sha
    if not (tree / "ground").is_dir():
        tree.mkdir(parents=True, exist_ok=True)
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", sha], check=True,
                                 capture_output=True).stdout
        with tempfile.TemporaryFile() as f:
            f.write(archive)
            f.seek(0)
            with tarfile.open(fileobj=f) as tar:
                tar.extractall(tree, filter="data")
    return tree


def run_once(tree: Path, scenario: Path, sim_s: float) -> dict:
    return run_many(tree, scenario, sim_s, 1)[0]


def run_many(tree: Path, scenario: Path, sim_s: float, k: int) -> list[dict]:
    """k runs of the variant at `tree` at once, each in its own process: their results."""
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")
    with tempfile.TemporaryDirectory() as tmp:
        files = [Path(tmp) / f"pos-{i}.npy" for i in range(k)]
        procs = [subprocess.Popen([sys.executable, "-c", CHILD, str(tree), str(scenario), str(sim_s),
                                   str(f)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                  cwd=tree, env=env) for f in files]
        outs = [p.communicate() for p in procs]
        results = []
        for p, (out, err), f in zip(procs, outs, files):
            if p.returncode != 0:
                raise subprocess.CalledProcessError(p.returncode, p.args, out, err)
            result = json.loads(out.strip().splitlines()[-1])
            if not Path(result["module"]).resolve().is_relative_to(tree.resolve()):
                raise RuntimeError(f"{tree}: imported {result['module']} instead of its own code")
            result["pos_ned_m"] = np.load(f)
            results.append(result)
    return results


def _load() -> str:
    return "/".join(f"{x:.2f}" for x in os.getloadavg())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scenarios", type=Path, nargs="*", default=list(DEFAULT_SCENARIOS))
    ap.add_argument("--base", default=DEFAULT_BASE, help="the commit to compare with (default %(default)s)")
    ap.add_argument("--sim-seconds", type=float, default=60.0, help="sim time per run (default %(default)s)")
    ap.add_argument("--runs", type=int, default=3, help="runs per variant and scenario (default %(default)s)")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                    help="runs at once for missions per hour on this machine (default: one per CPU, "
                         "%(default)s; 0: skip)")
    args = ap.parse_args(argv)
    if not args.sim_seconds > 0 or args.runs < 1 or args.workers < 0:
        ap.error("--sim-seconds must be > 0, --runs >= 1 and --workers >= 0")
    from cloudtrack.scenario import load_scenario

    base = base_tree(args.base)
    print(f"{os.cpu_count()} CPUs, load average {_load()} (1/5/15 min); base {args.base} in {base}; "
          f"{args.sim_seconds:g} sim s per run, min of {args.runs} runs, variants taking turns")
    for path in args.scenarios:
        best = {"base": float("inf"), "current": float("inf")}
        best_cpu = dict(best)
        positions = Positions(path.name)
        for _ in range(args.runs):
            for name, tree in (("base", base), ("current", ROOT)):
                r = run_once(tree, path, args.sim_seconds)
                best[name] = min(best[name], r["wall_s"])
                best_cpu[name] = min(best_cpu[name], r["cpu_s"])
                positions.add(r)
        duration_s = load_scenario(path).run.duration_s
        rtf = {k: args.sim_seconds / v for k, v in best.items()}
        print(f"{path.name}: real-time factor base {rtf['base']:.1f}, current {rtf['current']:.1f}, "
              f"ratio x{rtf['current'] / rtf['base']:.2f}; missions of {duration_s:g} s per hour on one "
              f"core: base {3600 * rtf['base'] / duration_s:.0f}, current "
              f"{3600 * rtf['current'] / duration_s:.0f} (same positions: {positions.same()}); CPU time "
              f"base {best_cpu['base']:.2f} s, current {best_cpu['current']:.2f} s, ratio "
              f"x{best_cpu['base'] / best_cpu['current']:.2f}", flush=True)
        if args.workers:
            batch = {"base": float("inf"), "current": float("inf")}
            for _ in range(args.runs):
                for name, tree in (("base", base), ("current", ROOT)):
                    results = run_many(tree, path, args.sim_seconds, args.workers)
                    batch[name] = min(batch[name], max(r["wall_s"] for r in results))  # the slowest
                    for r in results:
                        positions.add(r)
            per_hour = {k: args.workers * 3600 * args.sim_seconds / (v * duration_s) for k, v in batch.items()}
            print(f"{path.name}: {args.workers} runs at once, missions of {duration_s:g} s per hour on this "
                  f"machine: base {per_hour['base']:.0f}, current {per_hour['current']:.0f} "
                  f"(x{per_hour['current'] / per_hour['base']:.2f}; load average {_load()})", flush=True)
    print(f"load average at the end {_load()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
