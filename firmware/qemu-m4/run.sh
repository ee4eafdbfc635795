#!/usr/bin/env bash
# Builds the QEMU board binaries and runs them on mps2-an386 (Cortex-M4F) with semihosting:
#   selftest: the device stack fed a real model table and demo through protocol packets, checked against
#             the f64 reference of fixtures/generate.py (exits non-zero on any mismatch);
#   bench:    instructions per feature frame for 12 models x 10 states x 2-D, full covariance, with
#             -icount shift=0: ergodic (dense) transitions within INSTRUCTIONS_PER_FRAME_BUDGET (15000), and
#             the learner's left-to-right models within INSTRUCTIONS_PER_FRAME_LEFT_TO_RIGHT_BUDGET (8000);
#   auth_bench: instructions to check a signed frame's tag, a signed request through the dispatcher, and a
#             table's tag (printed, not budgeted).
# Exits non-zero when a build or run fails, the self-test fails, or the benchmark is over budget.
set -euo pipefail
cd "$(dirname "$0")"
budget=${INSTRUCTIONS_PER_FRAME_BUDGET:-15000}
lr_budget=${INSTRUCTIONS_PER_FRAME_LEFT_TO_RIGHT_BUDGET:-8000}

if ! command -v qemu-system-arm >/dev/null; then
    echo "run.sh: qemu-system-arm not found (Debian: apt-get install -y qemu-system-arm)" >&2
    exit 2
fi
rustup target add thumbv7em-none-eabihf >/dev/null 2>&1 || true

cargo build --release --bins
# The runner in .cargo/config.toml starts QEMU; a semihosting exit status becomes QEMU's exit status.
run() { timeout 120 cargo run --quiet --release --bin "$1"; }

echo "== self-test (qemu mps2-an386)"
run selftest

echo "== benchmark (qemu mps2-an386, -icount shift=0)"
out=$(run bench)
echo "$out"
n=$(sed -n 's/^instructions_per_frame: \([0-9]*\)$/\1/p' <<<"$out")
if [ -z "$n" ]; then
    echo "run.sh: the benchmark printed no instructions_per_frame line" >&2
    exit 1
fi
if [ "$n" -gt "$budget" ]; then
    echo "run.sh: $n instructions per frame exceeds the budget of $budget" >&2
    exit 1
fi
lr=$(sed -n 's/^instructions_per_frame_left_to_right: \([0-9]*\)$/\1/p' <<<"$out")
if [ -z "$lr" ]; then
    echo "run.sh: the benchmark printed no instructions_per_frame_left_to_right line" >&2
    exit 1
fi
if [ "$lr" -gt "$lr_budget" ]; then
    echo "run.sh: $lr instructions per frame (left-to-right) exceeds the budget of $lr_budget" >&2
    exit 1
fi
echo "== authentication cost (qemu mps2-an386, -icount shift=0)"
run auth_bench

echo "run.sh: self-test passed; $n instructions per frame ergodic (budget $budget), $lr left-to-right (budget $lr_budget)"
