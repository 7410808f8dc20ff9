"""scripts/bench_control.py runs: its per-UAV loop baseline agrees with the vectorised chain and
it reports every size and the offline simulation's real-time factor (no timing asserted)."""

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
