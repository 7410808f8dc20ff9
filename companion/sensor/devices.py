"""Particle sensors on the companion computer, read by the daemon's shell (blocking I/O).

A `ParticleDevice` is opened, read, closed; `read()` returns the newest measurement in the
scenario's density unit, or None when the device has none new since the last read. The SPS30
is the one written (`Sps30Uart`, Sensirion's maintained driver `sensirion-uart-sps30` over
SHDLC); an Alphasense OPC is another class with the same three methods and a `period_s`,
named in DEVICES. `DeviceReader` runs one device in a thread of its own, polling it
POLLS_PER_PERIOD times per measurement period so that a reading is handed on within a quarter
period of when it was made, and hands every reading to a callback (the daemon passes it to the
core on its event loop). A device that fails (unplugged, no answer) is logged, counted and
opened again every period; the core meanwhile sees the sensor go stale.
"""

from __future__ import annotations

import logging
import struct
import threading
from typing import Callable, Protocol

from companion.sensor.sources import DEVICE_PERIODS_S

logger = logging.getLogger(__name__)

POLLS_PER_PERIOD = 4
SPS30_BAUD = 115200
"""The SPS30's UART: 115 200 baud, 8N1 (datasheet, section 5.2)."""


class ParticleDevice(Protocol):
    period_s: float
    """Time between two of its measurements, s."""

    def open(self) -> None: ...

    def read(self) -> float | None:
        """The newest measurement (density units), None: none new since the last read."""

    def close(self) -> None: ...


class Sps30Uart:
    """A Sensirion SPS30 on a serial port, measuring in float format. The density is its
    number concentration of particles up to PM10 (nc_10p0, #/cm^3): a scenario flown with it
    gives its amplitudes in particles per cm^3."""

    period_s = DEVICE_PERIODS_S["sps30"]

    def __init__(self, port: str):
        self.port = port
        self._serial = None
        self._sensor = None

    def open(self) -> None:
        from sensirion_driver_adapters.shdlc_adapter.shdlc_channel import ShdlcChannel
        from sensirion_shdlc_driver import ShdlcSerialPort
        from sensirion_uart_sps30.commands import OutputFormat
        from sensirion_uart_sps30.device import Sps30Device

        self._serial = ShdlcSerialPort(port=self.port, baudrate=SPS30_BAUD)
        self._sensor = Sps30Device(ShdlcChannel(self._serial))
        try:
            self._sensor.stop_measurement()  # it may still measure from a previous run
        except Exception:  # noqa: BLE001 - refused in idle mode; that is the state we want
            pass
        self._sensor.start_measurement(OutputFormat.OUTPUT_FORMAT_FLOAT)

    def read(self) -> float | None:
        try:
            values = self._sensor.read_measurement_values_float()
        except struct.error:  # the driver unpacks the empty frame of "no new values" and fails
            return None
        if not values:
            return None
        return float(values[8])  # nc_10p0

    def close(self) -> None:
        if self._serial is not None:
            try:
                self._sensor.stop_measurement()
            except Exception:  # noqa: BLE001 - closing anyway
                pass
            self._serial.close()
        self._serial = self._sensor = None


DEVICES: dict[str, Callable[[str], ParticleDevice]] = {"sps30": Sps30Uart}
"""The devices of cloudtrack.sensor.SENSOR_DEVICES, by name: each made from its port."""


class DeviceReader:
    """One device in a thread: `on_reading(value)` for every reading, from that thread."""

    def __init__(self, device: ParticleDevice, on_reading: Callable[[float], None]):
        self.device = device
        self.on_reading = on_reading
        self.failures = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="particle-sensor", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)

    def _run(self) -> None:
        d, poll_s = self.device, self.device.period_s / POLLS_PER_PERIOD
        opened = False
        while not self._stop.is_set():
            try:
                if not opened:
                    d.open()
                    opened = True
                    logger.info("particle sensor %s open", type(d).__name__)
                value = d.read()
            except Exception as exc:  # noqa: BLE001 - any device failure: logged, counted, retried
                self.failures += 1
                if self.failures & (self.failures - 1) == 0:
                    logger.warning("particle sensor failed (%d so far): %s", self.failures, exc)
                if opened:
                    try:
                        d.close()
                    except Exception:  # noqa: BLE001
                        pass
                opened = False
                self._stop.wait(d.period_s)
                continue
            if value is not None:
                self.on_reading(value)
            self._stop.wait(poll_s)
        if opened:
            try:
                d.close()
            except Exception:  # noqa: BLE001
                pass
