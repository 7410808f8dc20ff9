#!/usr/bin/env python3
"""Benchmark of a whole mission over MAVLink in lockstep: this tree against a baseline tree.

Runs `scripts/run_mission.py SCENARIO --clock lockstep` (the SITL and one companion daemon per
UAV as separate processes, real UDP) from this tree and from `--base` (a checkout of the code
to compare against, e.g. `git worktree add ../base <commit>` with its `.venv` linked), taking
turns, and prints each run's real-time factor (sim s per wall s, from its summary.json) and
the ratio this/base of the same round. Both trees fly the same scenario; their holders (who
holds which maximum) are printed beside, since a faster run that flies differently would not
be the same mission. Each tree runs with its own code: the interpreter runs in the tree's root
(the venv's path hook puts the working tree first).

    .venv/bin/python scripts/bench_mission.py --base ../perf-base [--duration 120] [--repeat 2]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run(tree: Path, scenario: Path, duration_s: float | None, port_offset: int,
        out: Path) -> dict:
    """One lockstep mission flown by `tree`'s code; its summary.json."""
    python = tree / ".venv" / "bin" / "python"
    args = [str(python), "scripts/run_mission.py", str(scenario), "--out", str(out),
            "--clock", "lockstep", "--port-offset", str(port_offset), "-q"]
    if duration_s is not None:
        args += ["--duration", f"{duration_s:g}"]
    started = time.perf_counter()
    subprocess.run(args, cwd=tree, check=True, stdout=subprocess.DEVNULL,
                   env={**os.environ, "PYTHONHASHSEED": "0"})
    summary = json.loads((out / "summary.json").read_text())
    summary["bench_wall_s"] = time.perf_counter() - started
    return summary


def holders(summary: dict) -> str:
    return ",".join(str(m["holder"]) for m in summary["maxima"])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--base", type=Path, required=True, help="the baseline tree (with its .venv)")
    p.add_argument("--scenario", type=Path, default=Path("scripts/scenarios/paper.toml"),
                   help="relative to each tree's root (default the paper's)")
    p.add_argument("--duration", type=float, default=None,
                   help="sim seconds (default the scenario's duration_s)")
    p.add_argument("--repeat", type=int, default=1, help="rounds of (base, this)")
    p.add_argument("--port-offset", type=int, default=2400,
                   help="added to every UDP port (default 2400: beside a default swarm)")
    args = p.parse_args()
    base = args.base.resolve()
    print(f"lockstep mission {args.scenario}, {args.duration or 'full'} sim s; real-time "
          f"factor (sim s / wall s) of {base} (base) and {ROOT} (this), taking turns")
    print(f"{'round':>5} {'base x':>8} {'this x':>8} {'this/base':>9} {'holders base':>12} "
          f"{'holders this':>12}")
    ratios = []
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.repeat):
            b = run(base, args.scenario, args.duration, args.port_offset, Path(tmp) / f"base{r}")
            t = run(ROOT, args.scenario, args.duration, args.port_offset, Path(tmp) / f"this{r}")
            ratio = t["real_time_factor"] / b["real_time_factor"]
            ratios.append(ratio)
            print(f"{r + 1:>5} {b['real_time_factor']:>8.2f} {t['real_time_factor']:>8.2f} "
                  f"{ratio:>9.2f} {holders(b):>12} {holders(t):>12}", flush=True)
    if len(ratios) > 1:
        print(f"this/base over {len(ratios)} rounds: median {statistics.median(ratios):.2f} "
              f"({min(ratios):.2f}..{max(ratios):.2f})")


if __name__ == "__main__":
    sys.exit(main())
