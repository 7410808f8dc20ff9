"""The processes of a mission run: the SITL and one companion daemon per UAV, each with its log
file, supervised so that a run never hangs and never leaves a process behind."""

from __future__ import annotations

import asyncio
import ctypes
import logging
import os
import signal
import sys
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

log = logging.getLogger("ground.run")

STOP_GRACE_S = 5.0
"""Wall seconds a process gets to exit after SIGTERM before it is killed."""
LOG_TAIL_LINES = 25
"""Lines of a failed process's log shown."""


class ProcessFailed(RuntimeError):
    """A process of the run ended before it should have; the message carries its log's tail."""


PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:
    """In the child before exec (Linux): SIGTERM when the run's process dies, however it dies,
    so that a killed run leaves no SITL or daemon behind."""
    ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


def entry_point(module: str) -> list[str]:
    """argv running a package's console entry (`module.cli:main`) with this interpreter."""
    return [sys.executable, "-c", f"import sys; from {module}.cli import main; sys.exit(main())"]


@dataclass
class Child:
    name: str
    argv: list[str]
    log_path: Path
    proc: asyncio.subprocess.Process | None = None
    expected_exit: bool = field(default=False)
    env: dict[str, str] = field(default_factory=dict)
    """Variables added to this process's environment."""
    cwd: Path | None = None
    """Its working folder (None: the run's)."""

    async def start(self) -> None:
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        logf = self.log_path.open("wb")
        try:
            self.proc = await asyncio.create_subprocess_exec(
                *self.argv, stdout=logf, stderr=asyncio.subprocess.STDOUT,
                stdin=asyncio.subprocess.DEVNULL, start_new_session=True, cwd=self.cwd,
                preexec_fn=_die_with_parent if sys.platform == "linux" else None,
                env={**os.environ, "PYTHONUNBUFFERED": "1", **self.env},
            )
        finally:
            logf.close()
        log.debug("started %s (pid %d): %s", self.name, self.proc.pid, " ".join(self.argv))

    @property
    def running(self) -> bool:
        return self.proc is not None and self.proc.returncode is None

    def tail(self, n: int = LOG_TAIL_LINES) -> str:
        try:
            with self.log_path.open("r", errors="replace") as f:
                return "".join(deque(f, maxlen=n))
        except FileNotFoundError:
            return "(no log)\n"

    def failure(self, why: str) -> ProcessFailed:
        return ProcessFailed(f"{self.name} {why}; last lines of {self.log_path}:\n{self.tail()}")

    def kill(self) -> None:
        """SIGKILL, at once (a crash, as `kill -9` makes it); its exit is expected."""
        if self.running:
            self.expected_exit = True
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass

    async def stop(self) -> None:
        """SIGTERM (the daemon then puts its vehicle in hold), then SIGKILL after the grace."""
        if not self.running:
            return
        self.expected_exit = True
        try:
            os.killpg(self.proc.pid, signal.SIGTERM)
        except ProcessLookupError:
            return
        try:
            await asyncio.wait_for(self.proc.wait(), STOP_GRACE_S)
        except asyncio.TimeoutError:
            log.warning("%s did not stop within %.0f s of SIGTERM: killed", self.name, STOP_GRACE_S)
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            await self.proc.wait()


async def stop_all(children: list[Child]) -> None:
    await asyncio.gather(*(c.stop() for c in reversed(children)), return_exceptions=True)
