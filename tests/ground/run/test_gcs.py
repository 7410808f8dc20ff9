"""The ground station's bookkeeping of the daemons' mission events, which they repeat against
loss: each line shown once, each holder counted once, the earliest formed time kept."""

from cloudtrack.mavio.codec import MavCodec
from cloudtrack.mavio.tlog import TlogWriter
from cloudtrack.wire import format_formed, format_hold
from ground.run.gcs import GroundStation


def test_repeated_events_are_shown_and_counted_once(tmp_path):
    station = GroundStation(TlogWriter(tmp_path / "t.tlog"))
    daemon, reader = MavCodec(3, 191), MavCodec(255, 190)
    hold, formed = format_hold(3, [0.4, -199.7, -100.0], 84.1), format_formed(52.4)
    for _ in range(3):  # three copies of each arrive
        for text in (formed, hold):
            frame = daemon.encode(daemon.mav.statustext_encode(5, text.encode()))
            station.on_messages(reader.decode(frame), ("127.0.0.1", 1))
    assert station.notices == [f"UAV 3: {formed}", f"UAV 3: {hold}"]
    assert station.holders == {3: hold} and station.formed_t_s == 52.4
    station.tlog.close()
