#!/usr/bin/env bash
# The project's test command (the README's second command): every test of the workspace, release-optimised
# because the learner's tests train many HMMs.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo test --workspace --release
