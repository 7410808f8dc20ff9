"""Layer: top (the ground side). May import companion, sitl and cloudtrack; nothing imports it.

- `run/`: a mission over real MAVLink (the SITL and one daemon per UAV as processes, the
  recording ground station, the hand-off command, re-plotting a run);
- `offline/`: the offline simulation, companion.control's laws closed around sitl's vehicle
  model in one process;
- `report/`: what a run leaves behind: summary.json, Fig. 4 and Fig. 5, the tlog reader.
"""
