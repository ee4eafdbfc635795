#!/usr/bin/env python3
"""An independent CAN client: python-can's slcan interface and can-isotp ask the emulated controller behind
hil-sim's SLCAN adapter for its hello, and the reply is checked against the protocol's golden vectors.

Over CAN a packet (header ++ postcard body ++ CRC-32, no COBS) travels as one ISO-TP message; the host sends
on 0x6A0 and the device answers on 0x6A8 (11-bit), the protocol crate's defaults.

Usage: hello_can.py PORT [--golden protocol/tests/golden/vectors.json] [--timeout S] [--txid ID] [--rxid ID].
"""

import argparse
import struct
import sys
import zlib

import can
import isotp

import golden


def check(what, got, want):
    if got != want:
        sys.exit(f"FAIL {what}:\n  got  {got.hex(' ') if got else got}\n  want {want.hex(' ')}")
    print(f"ok   {what}: {got.hex(' ')}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("port")
    ap.add_argument("--golden", default=golden.DEFAULT_PATH)
    ap.add_argument("--timeout", type=float, default=5.0)
    ap.add_argument("--txid", type=lambda s: int(s, 0), default=0x6A0)
    ap.add_argument("--rxid", type=lambda s: int(s, 0), default=0x6A8)
    args = ap.parse_args()
    g = golden.load(args.golden)

    content = bytes([0x4D, 3, 1, 0, 0x00, 0x03])
    hello = content + struct.pack("<I", zlib.crc32(content))
    check("hello packet", hello, g["HELLO_PACKET"])

    bus = can.Bus(interface="slcan", channel=args.port, bitrate=500000, sleep_after_open=0)
    address = isotp.Address(isotp.AddressingMode.Normal_11bits, txid=args.txid, rxid=args.rxid)
    stack = isotp.CanStack(bus, address=address, params={"blocking_send": True})
    stack.start()
    try:
        stack.send(hello, send_timeout=args.timeout)
        reply = stack.recv(block=True, timeout=args.timeout)
    finally:
        stack.stop()
        bus.shutdown()
    if reply is None:
        sys.exit(f"FAIL no ISO-TP reply within {args.timeout} s on {args.port}")
    reply = bytes(reply)
    crc = struct.unpack("<I", reply[-4:])[0]
    if zlib.crc32(reply[:-4]) != crc:
        sys.exit(f"FAIL reply CRC {crc:#010x}, zlib.crc32 gives {zlib.crc32(reply[:-4]):#010x}")
    check("reply packet", reply, g["REPLY_PACKET"])
    print("hello_can: all checks passed")


if __name__ == "__main__":
    main()
