#!/usr/bin/env python3
"""An independent client of the marionette serial protocol (pyserial, cobs, zlib's CRC-32): sends a hello to
a device (hil-sim) on a serial port and checks the request and the reply against the protocol's golden vectors.

Packet = header [0x4D 'M', protocol version, direction (1 request, 2 response), tag] ++ postcard body
         ++ CRC-32 (zlib.crc32 of header and body, little-endian); frame = COBS(packet) ++ 0x00.

Usage: hello_serial.py PORT [--golden protocol/tests/golden/vectors.json] [--timeout S]. Exit 0 when every check passes.
"""

import argparse
import struct
import sys
import time
import zlib

import serial
from cobs import cobs

import golden

MAGIC, VERSION, REQUEST, RESPONSE = 0x4D, 3, 1, 2


def packet(direction, tag, body):
    content = bytes([MAGIC, VERSION, direction, tag]) + body
    return content + struct.pack("<I", zlib.crc32(content))


def check(what, got, want):
    if got != want:
        sys.exit(f"FAIL {what}:\n  got  {got.hex(' ')}\n  want {want.hex(' ')}")
    print(f"ok   {what}: {got.hex(' ')}")


def read_frame(port, timeout):
    """Bytes up to and including the next 0x00, skipping empty frames."""
    deadline = time.monotonic() + timeout
    buf = bytearray()
    while time.monotonic() < deadline:
        b = port.read(1)
        if not b:
            continue
        if b == b"\x00" and not buf:
            continue
        buf += b
        if b == b"\x00":
            return bytes(buf)
    sys.exit(f"FAIL no complete reply frame within {timeout} s on {port.port} (got {bytes(buf).hex(' ')})")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("port")
    ap.add_argument("--golden", default=golden.DEFAULT_PATH)
    ap.add_argument("--timeout", type=float, default=5.0)
    args = ap.parse_args()
    g = golden.load(args.golden)

    # Request::Hello is variant 0; Hello { protocol_version: 3 } is one varint byte.
    hello = packet(REQUEST, 0, bytes([0x00, VERSION]))
    check("hello packet", hello, g["HELLO_PACKET"])
    frame = cobs.encode(hello) + b"\x00"
    check("hello frame", frame, g["HELLO_FRAME"])

    # A host that speaks version 4 inside a version-3 packet (tag 7) must get a clear version error.
    stale = cobs.encode(packet(REQUEST, 7, bytes([0x00, 0x04]))) + b"\x00"

    with serial.Serial(args.port, 115200, timeout=0.1) as port:
        port.reset_input_buffer()
        port.write(frame)
        port.flush()
        reply_frame = read_frame(port, args.timeout)
        port.write(stale)
        port.flush()
        mismatch_frame = read_frame(port, args.timeout)
    check("reply frame", reply_frame, g["REPLY_FRAME"])
    if "MISMATCH_FRAME" in g:
        check("version-mismatch reply frame", mismatch_frame, g["MISMATCH_FRAME"])

    reply = cobs.decode(reply_frame[:-1])
    content, crc = reply[:-4], struct.unpack("<I", reply[-4:])[0]
    if zlib.crc32(content) != crc:
        sys.exit(f"FAIL reply CRC {crc:#010x}, zlib.crc32 gives {zlib.crc32(content):#010x}")
    if content[:4] != bytes([MAGIC, VERSION, RESPONSE, 0]):
        sys.exit(f"FAIL reply header {content[:4].hex(' ')}")
    # Response::Hello is variant 0, then HelloReply's protocol_version varint.
    if content[4] != 0 or content[5] != VERSION:
        sys.exit(f"FAIL reply body does not start with Hello(version {VERSION}): {content[4:].hex(' ')}")
    check("reply packet", reply, g["REPLY_PACKET"])
    print("hello_serial: all checks passed")


if __name__ == "__main__":
    main()
