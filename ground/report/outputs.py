"""All of a run's report files into its output folder."""

from __future__ import annotations

from pathlib import Path

from ground.report.plots import plot_separation, plot_trajectories
from ground.report.record import RunRecord
from ground.report.summary import write_summary

SUMMARY_FILE = "summary.json"
TRAJECTORIES_FILE = "trajectories.png"
SEPARATION_FILE = "separation.png"


def write_report(record: RunRecord, out_dir: str | Path) -> dict[str, Path]:
    """Write summary.json, trajectories.png (Fig. 4) and separation.png (Fig. 5) into
    `out_dir` (made if missing); returns the paths by name."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return {
        "summary": write_summary(record, out / SUMMARY_FILE),
        "trajectories": plot_trajectories(record, out / TRAJECTORIES_FILE),
        "separation": plot_separation(record, out / SEPARATION_FILE),
    }
