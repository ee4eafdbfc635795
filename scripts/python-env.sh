#!/usr/bin/env bash
# Creates the Python environment of the independent clients under tests/python/ (pyserial, cobs,
# python-can, can-isotp) in .venv-tests at the repository root, and prints the interpreter to export as
# MARIONETTE_PYTHON. Idempotent: an existing venv is reused and only topped up.
set -euo pipefail
cd "$(dirname "$0")/.."

venv=.venv-tests
if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
fi
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check \
    pyserial cobs python-can can-isotp
"$venv/bin/python" -c 'import serial, cobs, can, isotp' # fail here, not in the tests, if one is missing
echo "$PWD/$venv/bin/python"
