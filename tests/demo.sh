#!/usr/bin/env bash
# The run command: set-up, the CLI on the bundled sample pair, then the web app on the same sample.
set -euo pipefail
cd "$(dirname "$0")/.."
bash tests/setup.sh
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp/xdg-$(id -u)}"
mkdir -p "$XDG_RUNTIME_DIR"
cargo run --bin refpose -- demo --out out/demo
# The web app on the same sample, served on 127.0.0.1 only (Ctrl-C stops it).
bash tests/build_web.sh
exec node tests/serve.mjs "${PORT:-8080}"
