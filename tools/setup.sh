#!/usr/bin/env bash
# One-time (and idempotent) set-up: the Debian package open3d needs, a virtual
# environment in .venv/ with the pinned dependencies, and this package installed
# in editable mode. Sourced by tools/run.sh and tools/test.sh; safe to run twice.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PY="${PYTHON:-python3}"

need_apt=()
# open3d links against libusb-1.0 at import time
if ! ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then need_apt+=(libusb-1.0-0); fi
# python3 -m venv needs ensurepip (python3-venv on Debian's own Python)
if ! "$PY" -c 'import ensurepip' >/dev/null 2>&1; then need_apt+=(python3-venv); fi
if [ ${#need_apt[@]} -gt 0 ]; then
  SUDO=""
  if [ "$(id -u)" -ne 0 ]; then
    command -v sudo >/dev/null || { echo "setup: need root (or sudo) to apt-get install ${need_apt[*]}" >&2; exit 1; }
    SUDO=sudo
  fi
  echo "setup: installing Debian packages: ${need_apt[*]}"
  $SUDO apt-get install -y -q "${need_apt[@]}" >/dev/null 2>&1 \
    || { $SUDO apt-get update -q >/dev/null && $SUDO apt-get install -y -q "${need_apt[@]}" >/dev/null; }
fi

VENV="$ROOT/.venv"
STAMP="$VENV/.descloc-installed"
# pycolmap: the pinned CPU wheel (cpu), or COLMAP with CUDA (cuda12: PyPI's pycolmap-cuda12 of
# the same version, the same `import pycolmap`). DESCLOC_PYCOLMAP picks it; without it, the
# one installed before stays. DESCLOC_SETUP_DRY_RUN=1 prints the install commands instead.
VARIANT_FILE="$VENV/.descloc-pycolmap"
VARIANT="${DESCLOC_PYCOLMAP:-$(cat "$VARIANT_FILE" 2>/dev/null || echo cpu)}"
case "$VARIANT" in
  cpu | cuda12) ;;
  *) echo "setup: DESCLOC_PYCOLMAP must be cpu or cuda12, not '$VARIANT'" >&2; exit 1 ;;
esac
run() { if [ -n "${DESCLOC_SETUP_DRY_RUN:-}" ]; then echo "setup would run: $*"; else "$@"; fi; }
want="$(cat "$ROOT/requirements.lock" "$ROOT/pyproject.toml" | sha256sum | cut -d' ' -f1) $VARIANT"
if [ ! -x "$VENV/bin/python" ]; then
  echo "setup: creating $VENV"
  run "$PY" -m venv "$VENV"
fi
if [ ! -f "$STAMP" ] || [ "$(cat "$STAMP")" != "$want" ]; then
  echo "setup: installing pinned dependencies into $VENV (requirements.lock; pycolmap: $VARIANT)"
  version="$(sed -n 's/^pycolmap==//p' "$ROOT/requirements.lock")"
  run "$VENV/bin/python" -m pip install -q --upgrade pip
  # both wheels install the package pycolmap: never leave the two side by side
  if "$VENV/bin/python" -m pip show -q pycolmap-cuda12 >/dev/null 2>&1; then
    run "$VENV/bin/python" -m pip uninstall -q -y pycolmap-cuda12
  fi
  run "$VENV/bin/python" -m pip install -q -r "$ROOT/requirements.lock"
  if [ "$VARIANT" = cuda12 ]; then
    run "$VENV/bin/python" -m pip uninstall -q -y pycolmap
    run "$VENV/bin/python" -m pip install -q "pycolmap-cuda12==$version"
  fi
  run "$VENV/bin/python" -m pip install -q --no-deps -e "$ROOT"
  if [ -z "${DESCLOC_SETUP_DRY_RUN:-}" ]; then
    echo "$VARIANT" > "$VARIANT_FILE"
    echo "$want" > "$STAMP"
  fi
fi
export PATH="$VENV/bin:$PATH"
