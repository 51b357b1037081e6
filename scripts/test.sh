#!/usr/bin/env bash
# Set up (venv, Debian's chromium for the browser test) and run the whole test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
if ! command -v chromium >/dev/null 2>&1; then
    SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
    $SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq chromium >/dev/null
fi
./scripts/setup.sh
export MUJOCO_GL=egl RERUN_ANALYTICS=0
exec .venv/bin/python -m pytest -q "$@"
