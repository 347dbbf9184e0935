#!/usr/bin/env bash
# The browser build: the library for wasm32 (WebGPU), then its JS bindings into www/pkg.
# CARGO_TARGET_DIR is honoured, so the wasm build can keep its own target folder.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --lib --release --target wasm32-unknown-unknown
wasm-bindgen --target web --out-dir www/pkg "${CARGO_TARGET_DIR:-target}/wasm32-unknown-unknown/release/refpose.wasm"
echo "wasm: $(du -h www/pkg/refpose_bg.wasm | cut -f1) www/pkg/refpose_bg.wasm"
