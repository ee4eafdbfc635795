#!/usr/bin/env bash
# The project's test command (the README's second command): every test of the workspace, release-optimised
# because the learner's tests train many HMMs. The end-to-end tests start hil-sim themselves; the independent
# Python clients get their packages in .venv-tests (made here unless MARIONETTE_PYTHON names one).
set -euo pipefail
cd "$(dirname "$0")/.."
if [ -z "${MARIONETTE_PYTHON:-}" ]; then
    MARIONETTE_PYTHON="$(./scripts/python-env.sh | tail -n 1)"
    export MARIONETTE_PYTHON
fi
cargo test --workspace --release
