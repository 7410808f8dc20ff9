"""scripts/bench_control.py runs: its per-UAV loop baseline agrees with the vectorised chain and
it reports every size and the offline simulation's real-time factor; scripts/bench_sweep.py runs
a base commit beside the current code and reports missions per hour (no timing asserted)."""

import re
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parent.parent / "scripts" / "bench_control.py"
ROW = re.compile(r"^\s*(\d+)\s+(\d+)\s+\d+\s+\d+\s+\d+\s+\d+\s+[\d.]+\s+([\d.e+-]+)\s*$", re.M)


def test_quick_benchmark_checks_the_baseline_and_reports_each_size_and_the_real_time_factor():
    out = subprocess.run([sys.executable, str(SCRIPT), "--quick"], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    rows = {int(n): (int(pairs), float(diff)) for n, pairs, diff in ROW.findall(out.stdout)}
    assert sorted(rows) == [3, 10, 100], out.stdout
    assert all(pairs >= 1 for pairs, _ in rows.values()), "the repulsive terms were not exercised"
    assert all(diff < 1e-6 for _, diff in rows.values())
    assert re.search(r"N = 100: \d+ µs per vectorised step, (NOT )?under the 1 ms target", out.stdout)
    rtf = re.findall(r"offline simulation (\S+): 10 sim s in [\d.]+ wall s, real-time factor ([\d.]+)",
                     out.stdout)
    assert [name for name, _ in rtf] == ["paper.toml", "paper-measured.toml"]
    assert all(float(x) > 0 for _, x in rtf)
    assert "numpy" in out.stdout and "OPENBLAS_CORETYPE" in out.stdout


def test_help_explains_the_flags():
    out = subprocess.run([sys.executable, str(SCRIPT), "--help"], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0
    for flag in ("--quick", "--sizes", "--sim-seconds", "--scenario"):
        assert flag in out.stdout


SWEEP_BENCH = SCRIPT.parent / "bench_sweep.py"
SCENARIOS = SCRIPT.parent / "scenarios"


def test_sweep_benchmark_flies_base_and_current_alike_and_reports_missions_per_hour():
    """bench_sweep.py against HEAD (the same code): both fly the same positions, and it prints
    the real-time factors, their ratio and missions per hour on one core and on the machine."""
    out = subprocess.run([sys.executable, str(SWEEP_BENCH), "--base", "HEAD", "--sim-seconds", "2",
                          "--runs", "1", "--workers", "2", str(SCENARIOS / "paper.toml")],
                         capture_output=True, text=True, timeout=240)
    assert out.returncode == 0, out.stderr
    assert re.search(r"paper\.toml: real-time factor base [\d.]+, current [\d.]+, ratio x[\d.]+; missions "
                     r"of 420 s per hour on one core: base \d+, current \d+ \(same positions: yes\)", out.stdout)
    assert re.search(r"paper\.toml: 2 runs at once, missions of 420 s per hour on this machine: base \d+, "
                     r"current \d+ \(x[\d.]+; load average", out.stdout), out.stdout
