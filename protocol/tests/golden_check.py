#!/usr/bin/env python3
"""An independent reading of protocol/README.md: decodes the golden frames of tests/golden.rs with Python's
zlib CRC-32 and a COBS decoder written from the specification, and checks every field; recomputes the
signed request, the sealed replies and the table tag of section 10 with Python's hmac and hashlib. Exits
non-zero on a mismatch. Run: python3 protocol/tests/golden_check.py"""
import hashlib
import hmac
import math
import struct
import sys
import zlib


def cobs_decode(frame):
    assert frame[-1] == 0, "a frame ends in 0x00"
    data, out, i = frame[:-1], bytearray(), 0
    while i < len(data):
        code = data[i]
        assert code != 0
        out += data[i + 1:i + code]
        i += code
        if code != 0xFF and i < len(data):
            out.append(0)
    return bytes(out)


def varint(b, i):
    value, shift = 0, 0
    while True:
        byte = b[i]
        i += 1
        value |= (byte & 0x7F) << shift
        shift += 7
        if byte < 0x80:
            return value, i


def packet(hexframe, direction):
    p = cobs_decode(bytes.fromhex(hexframe))
    body, crc = p[:-4], struct.unpack("<I", p[-4:])[0]
    assert zlib.crc32(body) == crc, "CRC-32 over header and body"
    assert body[0] == 0x4D and body[1] == 3 and body[2] == direction, "magic, version, direction"
    return body[3], body[4:]


def main():
    tag, body = packet("04 4d 03 01 01 06 03 1e f4 11 64 00", 1)
    assert (tag, body) == (0, bytes([0, 3])), "Request::Hello { protocol_version: 3 }"

    tag, body = packet("04 4d 03 02 01 02 03 02 01 12 40 10 04 08 40 e0 ff 0f e0 ff 03 80 08 48 c9 6a 26 00", 2)
    assert tag == 0 and body[0] == 0, "Response::Hello"
    version, i = varint(body, 1)
    firmware = tuple(body[i:i + 3])
    i += 3
    max_models, i = varint(body, i)
    max_states, max_dim, channels = body[i], body[i + 1], body[i + 2]
    i += 3
    max_programs, i = varint(body, i)
    max_model_table, i = varint(body, i)
    max_motor_table, i = varint(body, i)
    max_packet, i = varint(body, i)
    assert i == len(body)
    got = (version, firmware, max_models, max_states, max_dim, channels, max_programs, max_model_table,
           max_motor_table, max_packet)
    assert got == (3, (0, 1, 0), 64, 16, 4, 8, 64, 262112, 65504, 1024), got

    tag, body = packet("06 4d 03 02 07 06 07 03 04 d5 a7 91 10 00", 2)
    assert (tag, body) == (7, bytes([6, 0, 3, 4])), "Error(VersionMismatch { device: 3, host: 4 })"

    tag, body = packet("07 4d 03 01 03 07 02 01 03 c0 3f 01 07 80 be 11 bc 9c 71 00", 1)
    assert tag == 3 and body[:2] == bytes([7, 2]) and struct.unpack("<2f", body[2:]) == (1.5, -0.25)

    tag, body = packet("0a 4d 03 01 09 0b fd cc 26 33 00", 1)
    assert (tag, body) == (9, bytes([11])), "Request::DeviceInfo"

    tag, body = packet("27 4d 03 02 09 07 1a 70 79 62 6f 61 72 64 20 76 31 2e 31 20 28 53 54 4d 33 32 46 34 30 35"
                       " 52 47 29 80 c8 d0 07 03 01 06 01 b8 92 3f 83 00", 2)
    assert tag == 9 and body[0] == 7, "Response::DeviceInfo"
    n, i = varint(body, 1)
    board = body[i:i + n].decode()
    core_hz, i = varint(body, i + n)
    got = (board, core_hz, body[i], body[i + 1], body[i + 2], body[i + 3], len(body) - i)
    # clock 3 = Internal, storage 1 = Volatile, can false, provisioning true.
    assert got == ("pyboard v1.1 (STM32F405RG)", 16_000_000, 3, 1, 0, 1, 4), got

    tag, body = packet("0d 4d 03 02 0a 06 0e d0 0f 3a 01 58 df 00", 2)
    assert tag == 10 and body[:2] == bytes([6, 14]) and varint(body, 2) == (2000, 4), "Error(Busy { retry_ms: 2000 })"
    signed_section()
    decisions_section()
    tables_section()
    print("golden vectors: ok")


def mac(key, domain, data, n=16):
    return hmac.new(key, domain + data, hashlib.sha256).digest()[:n]


def bare(hexpacket, direction):
    p = bytes.fromhex(hexpacket)
    content, crc = p[:-4], struct.unpack("<I", p[-4:])[0]
    assert zlib.crc32(content) == crc, "CRC-32 over everything before it"
    assert content[:3] == bytes([0x4D, 3, direction]), "magic, version, direction"
    return content


def signed_section():
    """Section 10, from its text: the key is the bytes 00..1f."""
    key = bytes(range(32))
    # Request::Play { concept_id: 3 } signed with counter 0x0102030405060708, packet tag 5.
    content = bare("4d 03 03 05 09 03 08 07 06 05 04 03 02 01 0a 38 0f b7 67 f5 6f 9c 85 06 95 a9 7a c3 1e 2c"
                       " bb de 22 1c", 3)
    head, body, counter, tag = content[:4], content[4:-24], content[-24:-16], content[-16:]
    assert head[3] == 5 and body == bytes([9, 3]), "Play is request 9, concept id 3"
    assert struct.unpack("<Q", counter)[0] == 0x0102030405060708, "counter, u64 little-endian"
    assert tag == mac(key, b"marionette/v2/request", content[:-16]), "request tag"
    # The sealed Ok to it: the request's tag, then the reply's header and body.
    ok = bare("4d 03 04 05 01 59 f5 81 15 93 d4 42 35 88 37 7e 2b 84 f6 7e d8 8c 6b 48 3b", 4)
    assert ok[4:-16] == bytes([1]) and ok[-16:] == mac(key, b"marionette/v2/response", tag + ok[:-16])
    # The sealed Error(Replayed { mark: 1000 }): error 6, WireError 16, varint 1000.
    rep = bare("4d 03 04 05 06 10 e8 07 f2 f0 2f 30 69 22 04 9d ca 41 4f c8 8a 01 b7 31 ba af 08 2f", 4)
    assert rep[4:-16] == bytes([6, 16, 0xE8, 0x07])
    assert rep[-16:] == mac(key, b"marionette/v2/response", tag + rep[:-16])
    # A plain refusal: Error(Unauthenticated(BadTag)) = 06 0f 01.
    assert bare("4d 03 02 05 06 0f 01 d0 4a 28 87", 2)[4:] == bytes([6, 15, 1])
    # SetKey (request 12) carries the 32 key bytes with no length prefix.
    tag, body = packet("06 4d 03 01 04 0c 24 01 02 03 04 05 06 07 08 09 0a 0b 0c 0d 0e 0f 10 11 12 13 14 15 16 17"
                       " 18 19 1a 1b 1c 1d 1e 1f d3 26 20 43 00", 1)
    assert (tag, body) == (4, bytes([12]) + key), "Request::SetKey"
    # The tag of the four bytes "MMOT": the whole HMAC-SHA256.
    assert mac(key, b"marionette/v2/table", b"MMOT", 32) == bytes.fromhex(
        "60c6b56a697677d88bb4f01794781e876d2277dd0ad4e1bdc3897f1ef28a449b")


def decisions_section():
    """Sections 3 and 7.1: the decision in Ranking and Guess, the rollback request and its refusal."""
    content = bare("4d 03 02 06 05 0c 06 63 69 72 63 6c 65 01 01 00 03 00 00 a4 c1 01 03 00 00 c0 3f b1 a1 67 75", 2)
    b = content[4:]
    assert content[3] == 6 and b[0] == 5, "Response::Ranking"
    frames, i = varint(b, 1)
    n, i = varint(b, i)
    name = b[i:i + n].decode()
    count, i = varint(b, i + n)
    model_id, i = varint(b, i)
    kind = b[i]
    concept, i = varint(b, i + 1)
    ll = struct.unpack("<f", b[i:i + 4])[0]
    i += 4
    assert b[i] == 1, "recognized: Some"
    recognized, i = varint(b, i + 1)
    margin = struct.unpack("<f", b[i:i + 4])[0]
    assert i + 4 == len(b)
    assert (frames, name, count, model_id, kind, concept, ll, recognized, margin) == (
        12, "circle", 1, 1, 0, 3, -20.5, 3, 1.5)
    b = bare("4d 03 02 06 04 08 02 01 04 00 00 10 c1 00 00 00 00 80 3e 3e 40 36 d3", 2)[4:]
    # Guess: frames 8, Score { 2, Exemplar, 4, -9.0 }, name "", recognized None, margin 0.25.
    assert b[:5] == bytes([4, 8, 2, 1, 4]) and struct.unpack("<f", b[5:9])[0] == -9.0
    assert b[9:11] == bytes([0, 0]) and struct.unpack("<f", b[11:])[0] == 0.25
    tag, body = packet("0b 4d 03 01 0b 0d 01 9e 04 e4 33 00", 1)
    assert (tag, body) == (11, bytes([13, 1])), "Request::TableActivateRollback(Motor) is request 13"
    assert bare("4d 03 02 0b 06 12 07 05 58 c8 a8 d9", 2)[4:] == bytes([6, 18, 7, 5]), "Error(RolledBack { active: 7, offered: 5 })"


def tables_section():
    """Sections 7 and 8: the common header, the records, the MTAG trailer and its tag."""
    key = bytes(range(32))

    def header(t, magic):
        assert t[:4] == magic and struct.unpack("<HH", t[4:8]) == (2, 1), "magic, version 2, one record"
        assert t[14:24] == bytes(10), "reserved"
        assert t[-36:-32] == b"MTAG", "trailer"
        assert t[-32:] == mac(key, b"marionette/v2/table", t[:-32], 32), "the tag of every byte before it"
        return struct.unpack("<I", t[8:12])[0], t[12], t[13], struct.unpack("<I", t[24:28])[0]

    t = bytes.fromhex("4d 4d 4f 54 02 00 01 00 05 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 1c 00 00 00 02 00 03 00"
                        " 00 00 00 00 64 00 fa 00 00 00 00 00 dc 05 dc 05 dc 05 dc 05 dc 05 dc 05 dc 05 dc 05 40 06 40"
                        " 06 40 06 40 06 40 06 40 06 40 06 40 06 78 05 dc 05 40 06 a4 06 08 07 6c 07 d0 07 e8 03 4d 54"
                        " 41 47 bc 01 49 40 07 88 c6 af 24 67 09 41 f4 b1 3a 47 89 17 bb e4 5d 61 b5 4b 2c f5 ee e7 37"
                        " 24 a7 cd")
    sequence, rule, flags, off = header(t, b"MMOT")
    assert (sequence, rule, flags, off) == (5, 0, 0, 28)
    concept, k, reserved = struct.unpack("<HHI", t[off:off + 8])
    durations = struct.unpack("<3H", t[off + 8:off + 14])
    assert (concept, k, reserved, durations, t[off + 14:off + 16]) == (2, 3, 0, (100, 250, 0), bytes(2))
    pulses = struct.unpack("<24H", t[off + 16:off + 64])
    assert pulses[:8] == (1500,) * 8 and pulses[16:] == (1400, 1500, 1600, 1700, 1800, 1900, 2000, 1000)
    assert off + 64 == len(t) - 36

    t = bytes.fromhex("4d 4d 44 4c 02 00 01 00 03 00 00 00 01 01 00 00 00 00 00 00 00 00 00 00 1c 00 00 00 01 00 01 01"
                        " 04 00 01 03 64 6f 74 00 00 00 00 00 00 00 00 00 00 00 00 00 00 01 00 00 00 00 c0 bf 00 00 00"
                        " 40 00 00 80 c0 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 80 3f 00 00 00 3f 00 00"
                        " 00 40 d7 35 67 be 4d 54 41 47 70 cf 8d 9c 86 1b 9e cc 04 03 34 19 50 d2 70 af 94 bb f9 60 fe"
                        " 4d f9 79 69 ec 23 ab e5 a4 09 8e")
    sequence, rule, flags, off = header(t, b"MMDL")
    assert (sequence, rule, flags, off) == (3, 1, 1, 28), "AllModels, rejection on"
    r = t[off:]
    model_id, kind, n, concept, d, name_len = struct.unpack("<HBBHBB", r[:8])
    name = r[8:8 + name_len].decode()
    band, norm = r[24], r[25]
    offset, scale, threshold = struct.unpack("<3f", r[28:40])
    assert (model_id, kind, n, concept, d, name) == (1, 1, 1, 4, 1, "dot")
    assert (band, norm, r[26:28], offset, scale, threshold, r[40:48]) == (0, 1, bytes(2), -1.5, 2.0, -4.0, bytes(8))
    log_init, log_a, a, mean, u, log_norm = struct.unpack("<6f", r[48:72])
    assert (log_init, log_a, a, mean, u) == (0.0, 0.0, 1.0, 0.5, 2.0)
    assert abs(log_norm - (-0.5 * math.log(2 * math.pi) + math.log(u))) < 1e-6
    assert off + 72 == len(t) - 36


if __name__ == "__main__":
    try:
        main()
    except AssertionError as e:
        print("golden vectors: FAILED:", e)
        sys.exit(1)
