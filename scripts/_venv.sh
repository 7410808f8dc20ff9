# Sourced by scripts/test and scripts/demo: make .venv at the repository root on first use, reuse it after.
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv"
STAMP="$VENV/.installed-$(sha1sum "$ROOT/pyproject.toml" | cut -c1-12)"
if [ ! -x "$VENV/bin/python" ]; then
    echo "cloudtrack: creating $VENV (first use)" >&2
    python3 -m venv "$VENV"
fi
if [ ! -f "$STAMP" ]; then
    echo "cloudtrack: installing cloudtrack and its test dependencies into $VENV" >&2
    "$VENV/bin/python" -m pip install --quiet --upgrade pip
    "$VENV/bin/python" -m pip install --quiet -e "$ROOT[test,fast]"
    rm -f "$VENV"/.installed-*
    touch "$STAMP"
fi
# Byte-compile the project where it changed (about 0.1 s when nothing did): with
# PYTHONDONTWRITEBYTECODE set, Python would compile it again in every process the tests start.
"$VENV/bin/python" -m compileall -q "$ROOT/cloudtrack" "$ROOT/companion" "$ROOT/sitl" "$ROOT/scripts" "$ROOT/tests" >/dev/null
export PATH="$VENV/bin:$PATH"
