#!/usr/bin/env python3
"""Benchmark: lockstep under datagram loss, as a speed ratio against an unimpaired run.

The SITL and one companion daemon per UAV run as processes (as `run_mission.py` starts them);
between each vehicle and its daemon a seeded `LossProxy` loses `--loss` of the datagrams in the
chosen directions. Each run flies `--duration` sim seconds of the scenario in lockstep; the
figure is the SITL's own (sim seconds per wall second from its first tick to its last, process
start-up left out), and `ratio` is that over the unimpaired run's, measured in the same process
just before. `timeouts` counts the ticks a companion did not answer within the answer timeout
(the SITL then stops waiting for it: it ran ahead). The aim (issue 13): >= 1/3 at 5 % loss,
>= 1/10 at 20 %, with no timeouts.

    .venv/bin/python scripts/bench_loss.py [--scenario FILE] [--duration S] [--loss 0.05 0.2]
                                           [--direction both|to-companion|to-vehicle]
"""

from __future__ import annotations

import argparse
import asyncio
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cloudtrack.scenario import load_scenario  # noqa: E402
from ground.run.loss_proxy import LossProxy  # noqa: E402
from tests.companion.processes import free_port_block  # noqa: E402

HOST = "127.0.0.1"


async def _wait_log(path: Path, text: str, proc: subprocess.Popen, timeout_s: float) -> None:
    t_end = time.monotonic() + timeout_s
    while text not in path.read_text():
        if proc.poll() is not None or time.monotonic() > t_end:
            raise RuntimeError(f"{text!r} not in {path}:\n{path.read_text()[-2000:]}")
        await asyncio.sleep(0.02)


async def run_once(scenario: str, n_uav: int, duration_s: float, loss: float, direction: str,
                   seed: int, logs: Path) -> tuple[float, int]:
    """Sim seconds per wall second of one lockstep run, and its answer timeouts."""
    base = free_port_block(4 * n_uav)
    vehicle, companion, bus = base, base + n_uav, base + 2 * n_uav
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    procs, proxies = [], []
    try:
        for k in range(1, n_uav + 1):
            log = logs / f"companion{k}-{loss}.log"
            peers = [a for j in range(1, n_uav + 1) if j != k
                     for a in ("--bus-peer", f"{HOST}:{bus + j - 1}")]
            p = subprocess.Popen(
                [sys.executable, "-m", "companion.cli", "--scenario", scenario, "--uav", str(k),
                 "--vehicle", f"udpin://{HOST}:{companion + k - 1}",
                 "--bus-bind", f"{HOST}:{bus + k - 1}", "--arm", *peers],
                cwd=ROOT, env=env, stdout=log.open("w"), stderr=subprocess.STDOUT)
            procs.append(p)
            await _wait_log(log, "companion of UAV", p, 20.0)
            proxies.append(await LossProxy.open(
                (HOST, companion + k - 1), seed=seed * 100 + k,
                to_target=loss if direction in ("both", "to-companion") else 0.0,
                to_client=loss if direction in ("both", "to-vehicle") else 0.0))
        sitl_log = logs / f"sitl-{loss}.log"
        p = subprocess.Popen(
            [sys.executable, "-m", "sitl.cli", "--scenario", scenario, "--clock", "lockstep",
             "--duration", str(duration_s), "--listen-port-base", str(vehicle),
             "--companion-port-base", str(proxies[0].listen_address[1]),
             "--gcs-port", "0", "--startup-timeout", "5", "--epoch", "0", "--bind", HOST],
            cwd=ROOT, env=env, stdout=sitl_log.open("w"), stderr=subprocess.STDOUT)
        procs.append(p)
        while p.poll() is None:
            await asyncio.sleep(0.05)
        text = sitl_log.read_text()
        done = re.search(r"done: ([0-9.]+) s sim in ([0-9.]+) s wall", text)
        if done is None:
            raise RuntimeError(f"the SITL did not finish:\n{text[-2000:]}")
        return float(done[1]) / float(done[2]), text.count("did not answer")
    finally:
        for p in procs:
            if p.poll() is None:
                p.terminate()
                p.wait(5)
        for p in proxies:
            p.close()


async def main_async(args: argparse.Namespace) -> int:
    n = load_scenario(args.scenario).n_uav
    if n != 1:  # a proxy per vehicle needs a companion port per vehicle, not a base + k - 1
        raise SystemExit(f"bench_loss.py flies one UAV; {args.scenario} has {n}")
    with tempfile.TemporaryDirectory() as tmp:
        logs = Path(tmp)
        base, base_timeouts = await run_once(args.scenario, n, args.duration, 0.0,
                                             args.direction, args.seed, logs)
        print(f"unimpaired: {base:.2f}x real time, timeouts {base_timeouts}")
        for loss in args.loss:
            speed, timeouts = await run_once(args.scenario, n, args.duration, loss,
                                             args.direction, args.seed, logs)
            print(f"loss {loss:.0%} ({args.direction}): {speed:.2f}x real time, "
                  f"ratio {speed / base:.3f}, timeouts {timeouts}")
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="tests/companion/scenarios/single.toml")
    ap.add_argument("--duration", type=float, default=20.0, metavar="S")
    ap.add_argument("--loss", type=float, nargs="+", default=[0.05, 0.2])
    ap.add_argument("--direction", choices=("both", "to-companion", "to-vehicle"), default="both")
    ap.add_argument("--seed", type=int, default=1)
    return asyncio.run(main_async(ap.parse_args()))


if __name__ == "__main__":
    sys.exit(main())
