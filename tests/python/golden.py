"""The protocol's golden vectors, read from protocol/tests/golden.rs (one copy of them, in the Rust tests)."""

import os
import re

DEFAULT_PATH = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "protocol", "tests", "golden.rs")


def load(path=DEFAULT_PATH):
    """Returns {name: bytes} for every `const NAME: &str = "hex ..."` in the file."""
    with open(path, encoding="utf-8") as f:
        text = f.read()
    vectors = {}
    for name, hexes in re.findall(r'const\s+([A-Z_]+)\s*:\s*&str\s*=\s*"([0-9a-fA-F\s]*)"', text):
        vectors[name] = bytes(int(b, 16) for b in hexes.split())
    for name in ("HELLO_FRAME", "HELLO_PACKET", "REPLY_FRAME", "REPLY_PACKET"):
        if name not in vectors:
            raise SystemExit(f"golden vector {name} not found in {path}")
    return vectors
