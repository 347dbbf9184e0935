#!/usr/bin/env bash
# The run command: set-up, then the pipeline on the bundled sample pair.
set -euo pipefail
cd "$(dirname "$0")/.."
bash tests/setup.sh
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp/xdg-$(id -u)}"
mkdir -p "$XDG_RUNTIME_DIR"
cargo run --bin refpose -- demo --out out/demo
