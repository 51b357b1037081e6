#!/usr/bin/env bash
# Set up and start the explorer on the shipped model: http://127.0.0.1:8000
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
exec .venv/bin/vcnode-app serve "$@"
