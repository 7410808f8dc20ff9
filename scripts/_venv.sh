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
export PATH="$VENV/bin:$PATH"
