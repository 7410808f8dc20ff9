"""`python -m ground.offline SCENARIO --out DIR`: fly a scenario offline and write its report."""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from ground.report.outputs import write_report
from cloudtrack.scenario import ScenarioError, load_scenario


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m ground.offline",
        description="Fly a scenario in the offline simulation (the laws of companion.control "
        "closed around the SITL's vehicle model in one process, no MAVLink) and write "
        "summary.json, trajectories.png (Fig. 4) and separation.png (Fig. 5).",
    )
    ap.add_argument("scenario", type=Path, help="scenario TOML file, e.g. scripts/scenarios/paper.toml")
    ap.add_argument("--out", type=Path, default=Path("runs/offline"), help="output folder (default: %(default)s)")
    ap.add_argument("--duration", type=float, default=None, help="override run.duration_s (sim seconds)")
    ap.add_argument("-q", "--quiet", action="store_true", help="no progress line, warnings only")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING if args.quiet else logging.INFO,
                        format="%(asctime)s %(name)s %(message)s", datefmt="%H:%M:%S")
    try:
        scenario = load_scenario(args.scenario)
        if args.duration is not None:
            if not args.duration > 0:
                raise ScenarioError("--duration", f"must be > 0, got {args.duration:g}")
            scenario = scenario.with_duration(args.duration)
    except ScenarioError as exc:
        print(f"error: scenario {args.scenario}: {exc}", file=sys.stderr)
        return 2

    from ground.offline.simulation import simulate  # numpy-heavy import after the cheap checks
    from ground.sweep.holdable import crossed_warning

    if (crossed := crossed_warning(scenario)) is not None:
        logging.getLogger("ground.offline").warning("scenario %s: %s", args.scenario, crossed)

    def progress(t_s, groups, n_found):
        phases = ", ".join(f"g{g.group_id}:{g.phase.value}({','.join(map(str, g.members))})" for g in groups)
        print(f"\r  t = {t_s:6.1f} / {scenario.run.duration_s:.0f} s  {phases}  maxima held: {n_found}   ",
              end="", file=sys.stderr, flush=True)

    run = simulate(scenario, progress=None if args.quiet else progress)
    if not args.quiet:
        print(file=sys.stderr)
    paths = write_report(run.record, args.out)
    for name, path in paths.items():
        print(f"{name}: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
