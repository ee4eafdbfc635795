#!/usr/bin/env python3
"""An independent signer of the marionette protocol, written from protocol/README.md section 10 alone
(Python's hmac and hashlib, zlib's CRC-32): against a provisioned device (hil-sim) it checks that its signed
requests are accepted with sealed replies, and that unsigned, forged, other-device, truncated and replayed
ones are refused with their reason. Over serial (pyserial, cobs) or, with --can, CAN (python-can slcan,
can-isotp).

Signed request: 4d 02 03 tag | body | counter (u64 LE) | HMAC-SHA256(key, "marionette/v2/request" ++ all
before)[:16] | CRC-32. Sealed reply: 4d 02 04 tag | body | HMAC-SHA256(key, "marionette/v2/response" ++
request tag16 ++ all before)[:16] | CRC-32. The key file holds 64 hexadecimal digits.

Usage: signed_client.py PORT --key FILE [--can] [--timeout S]. Exit 0 when every check passes.
"""

import argparse
import hashlib
import hmac
import struct
import sys
import time
import zlib

MAGIC, VERSION = 0x4D, 3
REQUEST, RESPONSE, SIGNED, SEALED = 1, 2, 3, 4
# Postcard bodies (README section 3): variant indices, then fields.
HELLO = bytes([0, VERSION])  # Request::Hello { protocol_version: 3 }
STOP = bytes([10])
STATUS_MOTOR = bytes([1, 1])  # TableStatus(Motor)


def varint(n):
    out = bytearray()
    while True:
        b = n & 0x7F
        n >>= 7
        out.append(b | (0x80 if n else 0))
        if not n:
            return bytes(out)


def read_varint(b, i):
    value, shift = 0, 0
    while True:
        byte = b[i]
        i += 1
        value |= (byte & 0x7F) << shift
        shift += 7
        if byte < 0x80:
            return value, i


def table_begin_motor(length, crc):
    """Request::TableBegin { kind: Motor, len, crc }: erases the device's inactive motor slot."""
    return bytes([2, 1]) + varint(length) + varint(crc)


def crc(content):
    return content + struct.pack("<I", zlib.crc32(content))


def plain(tag, body):
    return crc(bytes([MAGIC, VERSION, REQUEST, tag]) + body)


def signed(key, tag, body, counter):
    """The signed packet and its 16-byte tag."""
    head = bytes([MAGIC, VERSION, SIGNED, tag]) + body + struct.pack("<Q", counter)
    mac = hmac.new(key, b"marionette/v2/request" + head, hashlib.sha256).digest()[:16]
    return crc(head + mac), mac


class Serial:
    def __init__(self, port, timeout):
        import serial
        from cobs import cobs
        self.cobs = cobs
        self.port = serial.Serial(port, 115200, timeout=0.05)
        self.port.reset_input_buffer()
        self.timeout = timeout

    def send(self, packet):
        self.port.write(b"\x00" + self.cobs.encode(packet) + b"\x00")
        self.port.flush()

    def recv(self):
        deadline, buf = time.monotonic() + self.timeout, bytearray()
        while time.monotonic() < deadline:
            b = self.port.read(1)
            if not b:
                continue
            if b == b"\x00":
                if buf:
                    return self.cobs.decode(bytes(buf))
                continue
            buf += b
        return None

    def close(self):
        self.port.close()


class Can:
    def __init__(self, port, timeout):
        import can
        import isotp
        self.bus = can.Bus(interface="slcan", channel=port, bitrate=500000, sleep_after_open=0)
        address = isotp.Address(isotp.AddressingMode.Normal_11bits, txid=0x6A0, rxid=0x6A8)
        self.stack = isotp.CanStack(self.bus, address=address, params={"blocking_send": True})
        self.stack.start()
        self.timeout = timeout

    def send(self, packet):
        self.stack.send(packet, send_timeout=self.timeout)

    def recv(self):
        r = self.stack.recv(block=True, timeout=self.timeout)
        return bytes(r) if r is not None else None

    def close(self):
        self.stack.stop()
        self.bus.shutdown()


def fail(what):
    sys.exit(f"FAIL {what}")


def reply(link, tag):
    """The next reply with `tag`: (direction, body, tag16 or None, bytes the seal covers)."""
    while True:
        p = link.recv()
        if p is None:
            fail(f"no reply to tag {tag} within {link.timeout} s")
        content = p[:-4]
        if zlib.crc32(content) != struct.unpack("<I", p[-4:])[0]:
            continue
        if content[0] != MAGIC or content[1] != VERSION or content[3] != tag:
            continue
        if content[2] == SEALED:
            return SEALED, content[4:-16], content[-16:], content[:-16]
        if content[2] == RESPONSE:
            return RESPONSE, content[4:], None, None
        fail(f"reply direction {content[2]}")


def expect_sealed(link, key, tag, request_mac):
    direction, body, mac, covered = reply(link, tag)
    if direction != SEALED:
        fail(f"tag {tag}: a plain reply {body.hex(' ')} to a signed request")
    want = hmac.new(key, b"marionette/v2/response" + request_mac + covered, hashlib.sha256).digest()[:16]
    if not hmac.compare_digest(mac, want):
        fail(f"tag {tag}: the seal does not verify")
    return body


def expect_plain(link, tag, want, what):
    direction, body, _, _ = reply(link, tag)
    if direction != RESPONSE or body != want:
        fail(f"{what}: got direction {direction} body {body.hex(' ')}, want plain {want.hex(' ')}")
    print(f"ok   {what}: {body.hex(' ')}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("port")
    ap.add_argument("--key", required=True)
    ap.add_argument("--can", action="store_true")
    ap.add_argument("--timeout", type=float, default=3.0)
    args = ap.parse_args()
    with open(args.key, encoding="ascii") as f:
        key = bytes.fromhex(f.read().strip())
    if len(key) != 32:
        fail("the key file does not hold 32 bytes")
    link = Can(args.port, args.timeout) if args.can else Serial(args.port, args.timeout)
    # The counter only grows: microseconds since the Unix epoch are above anything a host sent before.
    counter = time.time_ns() // 1000
    try:
        # Accepted: a signed hello, then a signed change (TableBegin erases the inactive motor slot).
        packet, mac = signed(key, 1, HELLO, counter)
        link.send(packet)
        body = expect_sealed(link, key, 1, mac)
        if body[:2] != bytes([0, VERSION]):
            fail(f"signed hello: {body.hex(' ')}")
        print(f"ok   signed hello accepted, sealed reply verified: {body[:2].hex(' ')} ...")
        begin = table_begin_motor(16, 0)
        recorded, mac = signed(key, 2, begin, counter + 1)
        link.send(recorded)
        body = expect_sealed(link, key, 2, mac)
        if body != bytes([3, 0]):
            fail(f"signed TableBegin: {body.hex(' ')}, want Received {{ next_offset: 0 }} (03 00)")
        print(f"ok   signed TableBegin accepted: {body.hex(' ')}")

        # Refused: Error(Unauthenticated(Missing)) = 06 0f 00, (BadTag) = 06 0f 01.
        link.send(plain(3, begin))
        expect_plain(link, 3, bytes([6, 15, 0]), "unsigned TableBegin refused (Missing)")
        forged, _ = signed(key, 4, begin, counter + 2)
        forged = bytearray(forged)
        forged[-5] ^= 0x40  # one bit of the tag
        link.send(crc(bytes(forged[:-4])))
        expect_plain(link, 4, bytes([6, 15, 1]), "forged tag refused (BadTag)")
        other, _ = signed(hashlib.sha256(b"another device").digest(), 5, begin, counter + 3)
        link.send(other)
        expect_plain(link, 5, bytes([6, 15, 1]), "another device's key refused (BadTag)")
        truncated, _ = signed(key, 6, begin, counter + 4)
        link.send(crc(truncated[:-5]))
        expect_plain(link, 6, bytes([6, 15, 1]), "truncated tag refused (BadTag)")

        # Replayed: the recorded TableBegin after a later signed request.
        packet, mac = signed(key, 7, STATUS_MOTOR, counter + 5)
        link.send(packet)
        expect_sealed(link, key, 7, mac)
        link.send(recorded)
        recorded_mac = recorded[-20:-4]
        body = expect_sealed(link, key, 2, recorded_mac)
        if body[:2] != bytes([6, 16]):
            fail(f"replayed TableBegin: {body.hex(' ')}, want Error(Replayed) (06 10 ...)")
        mark, end = read_varint(body, 2)
        if (mark, end) != (counter + 5, len(body)):
            fail(f"replayed: mark {mark}, want {counter + 5}")
        print(f"ok   replayed TableBegin refused, sealed, mark {mark}: {body.hex(' ')}")

        # Stop is open to anyone.
        link.send(plain(8, STOP))
        expect_plain(link, 8, bytes([1]), "unsigned Stop carried out")
    finally:
        link.close()
    print("signed_client: all checks passed")


if __name__ == "__main__":
    main()
