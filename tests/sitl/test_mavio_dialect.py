"""The generated dialect: made once into the cache, its bytecode with it, so that the many
daemon and SITL processes of a run import it without compiling 17 000 lines each."""

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

LOAD = "from cloudtrack.mavio.dialects import load; print(load().__file__)"


def test_the_dialect_is_generated_once_with_its_bytecode_even_where_python_writes_none(tmp_path):
    env = dict(os.environ, CLOUDTRACK_CACHE=str(tmp_path), PYTHONDONTWRITEBYTECODE="1")
    run = lambda: subprocess.run([sys.executable, "-c", LOAD], env=env, check=True,  # noqa: E731
                                 capture_output=True, text=True).stdout.strip()
    source = Path(run())
    assert source.parent == tmp_path / "mavgen"
    bytecode = Path(importlib.util.cache_from_source(str(source)))
    assert bytecode.exists()
    made = (source.stat().st_mtime_ns, bytecode.stat().st_mtime_ns)
    assert Path(run()) == source
    assert (source.stat().st_mtime_ns, bytecode.stat().st_mtime_ns) == made, "made once"
