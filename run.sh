#!/usr/bin/env bash
# Set up and go. Two commands (see README):
#   bash run.sh main   -- set up, then execute the notebook sequence on the embedded default (writes out/notebooks/)
#   bash run.sh test   -- set up, then run the whole test suite (unit tests + notebooks)
# Set-up is idempotent: a venv in .venv (or $ATLASNET_VENV), torch 2.13.0 CPU installed *first* so that nothing
# can pull a multi-GB CUDA build, then this package with its notebook and test extras. The exact versions are in
# constraints.txt (pyproject.toml declares ranges, for people installing the package into their own environment).
set -euo pipefail
cd "$(dirname "$0")"
VENV="${ATLASNET_VENV:-.venv}"
PY="$VENV/bin/python"

quiet_pip() {  # pip's notes about this machine's local index folders are noise, not errors
  "$PY" -m pip install --disable-pip-version-check -q "$@" 2> >(grep -v "is ignored: it is neither" >&2)
}

setup() {
  if [ ! -x "$PY" ]; then
    python3 -m venv "$VENV"
  fi
  "$PY" -c 'import sys; assert sys.version_info >= (3, 11), sys.version' \
    || { echo "error: Python >= 3.11 is needed for $VENV" >&2; exit 1; }
  stamp="$VENV/.atlasnet-setup"
  want="$(cat pyproject.toml constraints.txt run.sh | sha256sum | cut -d' ' -f1)"
  if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
    quiet_pip -c constraints.txt torch
    quiet_pip -c constraints.txt -e ".[notebooks,test]"
    echo "$want" > "$stamp"
  fi
}

browser() {  # Debian's Chromium for tests/test_browser.py: Playwright drives it and never downloads a browser
  [ -x /usr/bin/chromium ] && return
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "installing Debian's chromium for the browser test ..." >&2
    apt-get update -qq >/dev/null
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null
  else
    echo "note: /usr/bin/chromium is missing (sudo apt-get install chromium): the browser test will be skipped" >&2
  fi
}

case "${1:-}" in
  main)
    setup
    shift
    exec "$PY" -m atlasnet_lib.paper notebooks --out out/notebooks "$@"
    ;;
  test)
    setup
    browser
    shift
    # The linters first (pyproject.toml's [tool.ruff] and [tool.importlinter]), then the tests; notebooks run in
    # quick mode (smaller trainings and samples, every cell executed), each under a timeout.
    "$PY" -m ruff check .
    "$PY" -m ruff format --check .  # one format (pyproject.toml's [tool.ruff.format])
    "$VENV/bin/lint-imports" --no-cache  # the layers of pyproject.toml's [tool.importlinter]
    ATLASNET_QUICK=1 exec "$PY" -m pytest --nbmake --nbmake-timeout=900 tests notebooks "$@"
    ;;
  *)
    echo "usage: bash run.sh main | test [extra args]" >&2
    exit 2
    ;;
esac
