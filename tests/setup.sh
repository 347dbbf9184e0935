#!/usr/bin/env bash
# Installs what a fresh machine lacks for building, running and testing refpose. Idempotent: each step
# checks first, so a second run costs seconds.
set -euo pipefail
cd "$(dirname "$0")/.."
SUDO=""
[ "$(id -u)" = 0 ] || SUDO=sudo

# Lavapipe (software Vulkan): the native tests and the CLI run on it when there is no GPU.
if ! ls /usr/share/vulkan/icd.d/lvp_icd.*.json >/dev/null 2>&1; then
  echo "setup: installing mesa-vulkan-drivers (lavapipe)"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq mesa-vulkan-drivers >/dev/null
fi

# Node runs the browser build's smoke test and benchmark (V8, the engine of Chromium).
if ! command -v node >/dev/null 2>&1; then
  echo "setup: installing nodejs"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq nodejs >/dev/null
fi

# Chromium (Debian's) and playwright-core drive the web app's end-to-end test; Chromium gives WebGPU
# (SwiftShader) with --enable-unsafe-webgpu.
if ! command -v chromium >/dev/null 2>&1; then
  echo "setup: installing chromium"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq chromium >/dev/null
fi
# binaryen's wasm-opt shrinks the browser build's wasm (tests/build_web.sh); Debian's binaryen makes modules
# Chromium refuses.
if [ ! -d node_modules/playwright-core ] || [ ! -x node_modules/.bin/wasm-opt ]; then
  echo "setup: npm ci (playwright-core, binaryen)"
  npm ci --no-audit --no-fund >/dev/null
fi

# The wasm32 target and the wasm-bindgen CLI that matches the wasm-bindgen crate (=0.2.130).
if ! rustup target list --installed | grep -qx wasm32-unknown-unknown; then
  echo "setup: adding the wasm32-unknown-unknown target"
  rustup target add wasm32-unknown-unknown
fi
if ! wasm-bindgen --version 2>/dev/null | grep -q "0.2.130"; then
  echo "setup: installing wasm-bindgen-cli 0.2.130 (about 1.5 min)"
  cargo install wasm-bindgen-cli --version 0.2.130 --debug
fi

mkdir -p "${XDG_RUNTIME_DIR:=/tmp/xdg-$(id -u)}"
