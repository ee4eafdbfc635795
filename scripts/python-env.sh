#!/usr/bin/env bash
# Creates the Python environment of the independent clients under tests/python/ (pyserial, cobs,
# python-can, can-isotp) and of the browser test (playwright, driving the system's Chromium; no browser is downloaded)
# in .venv-tests at the repository root, and prints the interpreter to export as
# MARIONETTE_PYTHON. Idempotent: an existing venv is reused and only topped up.
set -euo pipefail
cd "$(dirname "$0")/.."

venv=.venv-tests
if [ ! -x "$venv/bin/python" ]; then
    rm -rf "$venv"
    if ! python3 -m venv "$venv" >&2; then
        # Debian's python3 keeps venv (ensurepip) in a package of its own.
        rm -rf "$venv"
        apt-get update >&2 && apt-get install -y python3-venv >&2
        python3 -m venv "$venv" >&2
    fi
fi
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check \
    pyserial cobs python-can can-isotp playwright >&2
"$venv/bin/python" -c 'import serial, cobs, can, isotp, playwright' # fail here, not in the tests, if one is missing
echo "$PWD/$venv/bin/python"
