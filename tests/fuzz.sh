#!/usr/bin/env bash
# Fuzzes the decoders for longer than the test command's 2 s per target, under a memory limit:
#   bash tests/fuzz.sh TARGET|all SECONDS   each target (a test of tests/fuzz.rs) for SECONDS (default 60)
#   bash tests/fuzz.sh seeds                rewrites tests/fuzz/corpus/ from tests/fuzz/seeds.rs
# The fuzzing process runs under `ulimit -v FUZZ_MEMORY_KB` (default 4 GiB of address space): an
# allocation past the decoders' stated limits (512 MiB per image, 64 MiB per capture file) aborts it,
# and the input that did it stays in out/fuzz/last/TARGET.case. Panics and hangs are reported with their
# input in out/fuzz/crashes/TARGET/; commit those as tests/fuzz/regressions/TARGET/*.case.
set -euo pipefail
cd "$(dirname "$0")/.."
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp/xdg-$(id -u)}"
mkdir -p "$XDG_RUNTIME_DIR"
target="${1:?usage: tests/fuzz.sh TARGET|all|seeds [SECONDS]}"
if [ "$target" = seeds ]; then
  exec cargo test --test fuzz write_seeds -- --ignored
fi
seconds="${2:-60}"
filter=()
[ "$target" = all ] || filter=(--exact "$target")
# Built first, outside the limit: the compiler needs more address space than the code it fuzzes.
cargo test --no-run --test fuzz
set +e
(
  ulimit -v "${FUZZ_MEMORY_KB:-4194304}"
  FUZZ_SECONDS="$seconds" cargo test --test fuzz -- --test-threads=1 --nocapture "${filter[@]}"
)
rc=$?
set -e
if [ "$rc" -ne 0 ] && compgen -G "out/fuzz/last/*.case" >/dev/null; then
  echo "the run stopped inside an input (an abort: memory past the limit, a stack overflow):" >&2
  ls out/fuzz/last/*.case >&2
fi
exit "$rc"
