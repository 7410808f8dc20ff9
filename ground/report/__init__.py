"""What a mission run leaves behind (ground layer; DESIGN.md): summary.json, Fig. 4 and Fig. 5.

- `record`: `RunRecord`, the run's paths, maxima and hand-offs (from the offline simulation or
  from a tlog);
- `summary`: `summarize` / `write_summary` (summary.json);
- `plots`: `plot_trajectories` (Fig. 4, trajectories.png), `plot_separation` (Fig. 5,
  separation.png);
- `tlog`: `record_from_tlog`, a RunRecord from a MAVLink run's telemetry.tlog;
- `outputs`: `write_report`, all three files into a run's folder.

Importing this package imports none of them (matplotlib only with `plots`). The `ct:` status
texts the daemons send are the wire's (cloudtrack.wire).
"""
