#!/usr/bin/env bash
# The test command: set-up, lints, native tests on lavapipe, and the wasm32 build of the library.
set -euo pipefail
cd "$(dirname "$0")/.."
# Each step's seconds, printed as it ends and again at the end: where a cold run's time goes.
TIMES=""
step() {
  local t0=$SECONDS
  "$@"
  TIMES+="$(printf '%5d s  %s' $((SECONDS - t0)) "$*")"$'\n'
  echo "all.sh: $* took $((SECONDS - t0)) s"
}
step bash tests/setup.sh
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp/xdg-$(id -u)}"
mkdir -p "$XDG_RUNTIME_DIR"

step cargo fmt --check
step cargo clippy --all-targets -- -D warnings
# The tests record the refusals they check; the README's bad-input table is rendered from them.
rm -rf "${CARGO_TARGET_DIR:-target}/tmp/bad-inputs"
step cargo test
step bash tests/build_web.sh
# The browser build runs: the tract extractor on a sample picture in V8 (one repetition), then the web app
# end to end in headless Chromium (WebGPU on SwiftShader, and without WebGPU); it records the page's
# refusals beside the native tests'.
step node tests/bench/wasm_features.mjs 224 1
step node tests/e2e/app.mjs all
step node tests/bad_inputs.mjs --check
printf "all.sh: every step passed in %d s:\n%s" "$SECONDS" "$TIMES"
