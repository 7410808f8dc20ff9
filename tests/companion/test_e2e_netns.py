"""Two daemons on two "hosts" (network namespaces joined by a veth pair, made here) exchange
swarm state over the bus: each sees the other fresh, and one flies the group the other started
(its leader state crossed the link). Each host runs its own SITL, so the two vehicles' clocks
differ as two autopilots' would. Skipped where namespaces cannot be made."""

import os
import shutil
import signal
import subprocess
import sys
import time

import pytest

from tests.companion.processes import ROOT

SCENARIO = "tests/companion/scenarios/duo.toml"
SUBNET = "10.231.{}.{}"


def sh(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(args, capture_output=True, text=True)


@pytest.fixture
def hosts():
    """Two namespaces with 10.231.X.1 and .2 on a veth pair and a multicast route."""
    if os.geteuid() != 0 or shutil.which("ip") is None:
        pytest.skip("making network namespaces needs root and iproute2")
    tag = f"{os.getpid() % 10000}"
    x = os.getpid() % 250
    names = [f"ct{tag}a", f"ct{tag}b"]
    r = sh("ip", "netns", "add", names[0])
    if r.returncode != 0:
        pytest.skip(f"this machine cannot make network namespaces: {r.stderr.strip()}")
    try:
        sh("ip", "netns", "add", names[1])
        steps = [("ip", "link", "add", f"v{tag}a", "netns", names[0], "type", "veth", "peer",
                  "name", f"v{tag}b", "netns", names[1])]
        for i, ns in enumerate(names):
            dev = f"v{tag}{'ab'[i]}"
            steps += [("ip", "-n", ns, "link", "set", "lo", "up"),
                      ("ip", "-n", ns, "addr", "add", SUBNET.format(x, i + 1) + "/24", "dev", dev),
                      ("ip", "-n", ns, "link", "set", dev, "up"),
                      ("ip", "-n", ns, "route", "add", "224.0.0.0/4", "dev", dev)]
        for step in steps:
            r = sh(*step)
            if r.returncode != 0:
                pytest.skip(f"this machine cannot wire network namespaces ({' '.join(step)}): "
                            f"{r.stderr.strip()}")
        yield names, [SUBNET.format(x, 1), SUBNET.format(x, 2)]
    finally:
        for ns in names:
            sh("ip", "netns", "del", ns)


def in_ns(ns: str, log, *args: str) -> subprocess.Popen:
    return subprocess.Popen(["ip", "netns", "exec", ns, sys.executable, *args], cwd=ROOT,
                            stdout=log, stderr=subprocess.STDOUT,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})


@pytest.mark.e2e
@pytest.mark.parametrize("bus", ["unicast", "multicast"])
def test_two_daemons_on_two_hosts_fly_one_group(hosts, bus, tmp_path):
    names, addrs = hosts
    procs, logs = [], {}
    try:
        for k, ns in ((1, names[0]), (2, names[1])):
            logs[k] = tmp_path / f"companion{k}.log"
            if bus == "unicast":
                net = ["--bus-bind", f"{addrs[k - 1]}:14600", "--bus-peer", f"{addrs[2 - k]}:14600"]
            else:
                net = ["--bus-bind", "0.0.0.0:14600", "--bus-group", "239.255.77.1:14600"]
            procs.append(in_ns(ns, (tmp_path / f"sitl{k}.log").open("w"), "-m", "sitl.cli",
                               "--scenario", SCENARIO, "--uav", str(k), "--duration", "60"))
            procs.append(in_ns(ns, logs[k].open("w"), "-m", "companion.cli", "--scenario", SCENARIO,
                               "--uav", str(k), "--arm", "--neighbour-timeout", "3", *net))
        t_end = time.monotonic() + 20
        while time.monotonic() < t_end:
            one, two = logs[1].read_text(), logs[2].read_text()
            if "neighbour 2: fresh" in one and "neighbour 1: fresh" in two and \
                    "flying the laws" in one and "flying the laws" in two:
                break
            time.sleep(0.2)
        for p in procs[1::2]:
            p.send_signal(signal.SIGINT)
        for p in procs[1::2]:
            assert p.wait(10) == 0
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait(5)
    one, two = logs[1].read_text(), logs[2].read_text()
    assert "neighbour 2: fresh" in one and "neighbour 1: fresh" in two
    starters = [k for k, text in ((1, one), (2, two)) if "starting the mission" in text]
    assert len(starters) == 1, "one of them started the mission (whoever listened first)"
    assert "flying the laws" in one and "flying the laws" in two, \
        "the other flew the leader state that came across the link"
