#!/usr/bin/env bash
# The test command: set-up, lints, native tests on lavapipe, and the wasm32 build of the library.
set -euo pipefail
cd "$(dirname "$0")/.."
bash tests/setup.sh
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp/xdg-$(id -u)}"
mkdir -p "$XDG_RUNTIME_DIR"

cargo fmt --check
cargo clippy --all-targets -- -D warnings
cargo test
# The browser build: the same library for WebGPU, then its JS bindings.
cargo build --lib --release --target wasm32-unknown-unknown
wasm-bindgen --target web --out-dir www/pkg target/wasm32-unknown-unknown/release/refpose.wasm
echo "wasm: $(du -h www/pkg/refpose_bg.wasm | cut -f1) www/pkg/refpose_bg.wasm"
# The browser build runs: the tract extractor on a sample picture in V8 (one repetition).
node tests/bench/wasm_features.mjs 224 1
