#!/usr/bin/env bash
# The browser build: the library for wasm32 (WebGPU) in the size-minded `web` profile (Cargo.toml), its JS
# bindings into www/pkg, wasm-opt (npm's binaryen, tests/setup.sh installs it) over the wasm, and
# www/pkg/version.js, which names this build and the feature model for the service worker (www/sw.js).
# CARGO_TARGET_DIR is honoured, so the wasm build can keep its own target folder. wasm-opt takes minutes
# on this module: its output is kept in the target folder under the hash of its input and reused while the
# input is the same. WASM_OPT=0 skips it (a larger wasm, for a quick look only).
set -euo pipefail
cd "$(dirname "$0")/.."
target="${CARGO_TARGET_DIR:-target}"
cargo build --lib --profile web --target wasm32-unknown-unknown
wasm-bindgen --target web --out-dir www/pkg "$target/wasm32-unknown-unknown/web/refpose.wasm"

wasm=www/pkg/refpose_bg.wasm
if [ "${WASM_OPT:-1}" != 0 ]; then
  opt=node_modules/.bin/wasm-opt
  [ -x "$opt" ] || { echo "build_web: $opt is missing: run bash tests/setup.sh (npm ci installs binaryen)" >&2; exit 1; }
  # -Oz: the smallest code (the features, SIMD included, are read from the module's target_features).
  # --low-memory-unused lets it fold constant offsets into loads and stores (41 kB less in session 19):
  # Rust's wasm32 layout puts the stack's top and the static data at 1 MiB, so the low 1 kB is touched only
  # by a null pointer or a stack overflow, both bugs already.
  flags=(-Oz --low-memory-unused)
  key="$(cat <(echo "${flags[*]} $("$opt" --version)") "$wasm" | sha256sum | cut -c1-32)"
  kept="$target/wasm-opt/$key.wasm"
  if [ ! -f "$kept" ]; then
    mkdir -p "$target/wasm-opt"
    echo "build_web: wasm-opt ${flags[*]} on $(du -h "$wasm" | cut -f1) (minutes)"
    start=$SECONDS
    "$opt" "${flags[@]}" "$wasm" -o "$kept.tmp"
    mv "$kept.tmp" "$kept"
    echo "build_web: wasm-opt took $((SECONDS - start)) s"
  fi
  cp "$kept" "$wasm"
  find "$target/wasm-opt" -name '*.wasm' ! -name "$key.wasm" -delete # one build's is kept
fi

# The versions the page asks for its large files with, and the service worker keeps them under.
hash() { cat "$@" | sha256sum | cut -c1-16; }
cat > www/pkg/version.js <<EOF
// Written by tests/build_web.sh: hashes of this build (the wasm and its bindings) and of the feature model.
self.REFPOSE_VERSION = { build: '$(hash "$wasm" www/pkg/refpose.js)', model: '$(hash www/models/*.onnx)' };
EOF
echo "wasm: $(du -h "$wasm" | cut -f1) ($(stat -c %s "$wasm") bytes) $wasm"
