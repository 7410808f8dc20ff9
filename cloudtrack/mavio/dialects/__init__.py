"""cloudtrack's own MAVLink dialect, generated from its XML with pymavlink's mavgen (bottom layer).

`cloudtrack.xml` (beside this file) includes common.xml and adds the swarm-bus messages that have
no standard home. `load()` returns the generated pymavlink dialect module (the same kind of
module as `pymavlink.dialects.v20.common`, a superset of it). The code is generated on first use
into a cache directory, keyed by the XML's content and the pymavlink version, so an edited XML is
picked up and concurrent first starts of several daemons do not collide (atomic rename). Its
bytecode is written beside it once, also where PYTHONDONTWRITEBYTECODE is set: compiling the
17 000 generated lines would otherwise cost every process a quarter of a second at start.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import importlib.util
import io
import os
import py_compile
import shutil
import tempfile
from importlib.metadata import version
from pathlib import Path
from types import ModuleType

import pymavlink
from pymavlink.generator import mavgen

XML_DIR = Path(__file__).resolve().parent
_PYMAVLINK_XML = Path(pymavlink.__file__).resolve().parent / "dialects" / "v20"


class DialectError(RuntimeError):
    """The dialect XML could not be generated into Python code."""


def cache_dir() -> Path:
    """Where generated dialects go: $CLOUDTRACK_CACHE, else $XDG_CACHE_HOME or ~/.cache."""
    if os.environ.get("CLOUDTRACK_CACHE"):
        return Path(os.environ["CLOUDTRACK_CACHE"]) / "mavgen"
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "cloudtrack" / "mavgen"


@functools.cache
def load(name: str = "cloudtrack") -> ModuleType:
    """The generated dialect module for `<name>.xml` of this folder (generated if needed)."""
    xml = XML_DIR / f"{name}.xml"
    digest = hashlib.sha256(xml.read_bytes() + version("pymavlink").encode()).hexdigest()[:16]
    module_name = f"{name}_mavlink_{digest}"
    target = cache_dir() / f"{module_name}.py"
    if not target.exists():
        _generate(xml, target)
    _compile_once(target)
    spec = importlib.util.spec_from_file_location(module_name, target)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _compile_once(source: Path) -> None:
    """Write the bytecode of `source` where the import system looks for it, if it is not there;
    an unwritable cache only makes each start slower."""
    if Path(importlib.util.cache_from_source(str(source))).exists():
        return
    with contextlib.suppress(py_compile.PyCompileError, OSError):
        py_compile.compile(str(source), doraise=True)


def _generate(xml: Path, target: Path) -> None:
    """mavgen the XML (with pymavlink's common.xml and its includes beside it) into `target`."""
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="ct-mavgen-") as tmp:
        for included in ("common.xml", "standard.xml", "minimal.xml"):
            shutil.copy(_PYMAVLINK_XML / included, tmp)
        shutil.copy(xml, tmp)
        out = Path(tmp) / "generated.py"
        opts = mavgen.Opts(str(out), wire_protocol=mavgen.mavparse.PROTOCOL_2_0,
                           language="Python3", validate=False)
        log = io.StringIO()
        with contextlib.redirect_stdout(log), contextlib.redirect_stderr(log):
            ok = mavgen.mavgen(opts, [str(Path(tmp) / xml.name)])
        if not ok or not out.exists():
            raise DialectError(f"mavgen failed on {xml}:\n{log.getvalue()}")
        partial = target.with_suffix(f".{os.getpid()}.tmp")
        shutil.copy(out, partial)
        os.replace(partial, target)
