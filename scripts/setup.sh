#!/usr/bin/env bash
# Create the project's virtual environment and install useek with every extra.
# torch==2.13.0 goes first: a CPU build of it lies on local disk, while an unpinned torch would
# pull a multi-GB CUDA build. Re-running is cheap: nothing is reinstalled while pyproject.toml
# is unchanged.
set -euo pipefail
cd "$(dirname "$0")/.."

VENV="${VENV:-.venv}"
TORCH_SPEC="${TORCH_SPEC:-torch==2.13.0}"

pick_python() {
  for candidate in "${PYTHON:-}" python3.11 python3; do
    [ -n "$candidate" ] || continue
    if command -v "$candidate" >/dev/null 2>&1 &&
      "$candidate" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 10) else 1)'; then
      echo "$candidate"
      return 0
    fi
  done
  echo "setup: Python 3.10 or newer is required (3.11 recommended); set PYTHON=/path/to/python" >&2
  return 1
}

ensure_libusb() {
  # open3d-cpu imports libusb-1.0 at load time; Debian ships it as libusb-1.0-0.
  if ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then return 0; fi
  if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
    echo "setup: installing the system library libusb-1.0-0 (needed by open3d)"
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libusb-1.0-0 >/dev/null
  else
    echo "setup: WARNING: libusb-1.0 is missing and cannot be installed automatically." >&2
    echo "       Install it (Debian/Ubuntu: sudo apt-get install libusb-1.0-0) or open3d will not import." >&2
  fi
}

PY="$(pick_python)"
ensure_libusb
if [ ! -x "$VENV/bin/python" ]; then
  echo "setup: creating virtual environment $VENV with $PY"
  "$PY" -m venv "$VENV"
fi
STAMP="$VENV/.useek-install-stamp"
WANT="$(cat pyproject.toml scripts/setup.sh | sha256sum | cut -d' ' -f1)"
if [ -f "$STAMP" ] && [ "$(cat "$STAMP")" = "$WANT" ]; then
  exit 0
fi
echo "setup: installing $TORCH_SPEC, then useek[all] (a few minutes the first time)"
"$VENV/bin/python" -m pip install -q --disable-pip-version-check "$TORCH_SPEC"
"$VENV/bin/python" -m pip install -q --disable-pip-version-check -e ".[all]"
"$VENV/bin/python" -c "import torch, open3d, pybullet, useek" >/dev/null
echo "$WANT" >"$STAMP"
echo "setup: done ($("$VENV/bin/python" -c 'import torch; print("torch", torch.__version__)'))"
