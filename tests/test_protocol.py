"""The serial protocol (docs/protocol.md): CRC, frames, messages, and a decoder that survives
garbage, truncation and bit flips without ever yielding a frame whose CRC is wrong."""

from __future__ import annotations

import contextlib
import re
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from airsled.hardware.device import NANO
from airsled.hardware.protocol import (
    MAX_FRAME,
    MAX_PAYLOAD,
    Frame,
    FrameDecoder,
    Hello,
    HelloRequest,
    Motor,
    MsgType,
    Ping,
    Pong,
    ProtocolError,
    Reading,
    Status,
    crc16_ccitt,
    encode_frame,
    parse_message,
    position_to_um,
)

DOC = Path(__file__).resolve().parents[1] / "docs" / "protocol.md"
FUZZ = settings(
    max_examples=150, derandomize=True, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)


def crc_ok(frame: bytes) -> bool:
    return crc16_ccitt(frame[2:-2]) == frame[-2] | (frame[-1] << 8)


# -- CRC and framing ------------------------------------------------------------------------
def test_crc_is_ccitt_false_with_its_check_value():
    assert crc16_ccitt(b"123456789") == 0x29B1
    assert crc16_ccitt(b"") == 0xFFFF
    assert crc16_ccitt(b"56789", crc16_ccitt(b"1234")) == 0x29B1


def test_motor_50_frame_is_the_documented_bytes():
    assert Motor(50).encode() == bytes.fromhex("A55A011032CEEE")


def test_encode_frame_rejects_oversized_payloads():
    encode_frame(MsgType.PING, bytes(MAX_PAYLOAD))
    with pytest.raises(ValueError, match="exceeds"):
        encode_frame(MsgType.PING, bytes(MAX_PAYLOAD + 1))


def _doc_examples() -> dict[str, bytes]:
    text = DOC.read_text()
    block = text.split("## 6. Example frames", 1)[1].split("```text", 1)[1].split("```", 1)[0]
    out = {}
    for line in block.strip().splitlines():
        m = re.match(r"(.+?)\s{2,}((?:[0-9A-F]{2} ?)+)$", line.strip())
        assert m, f"unparsable example line in docs/protocol.md: {line!r}"
        out[m.group(1)] = bytes.fromhex(m.group(2))
    return out


def test_the_examples_of_docs_protocol_md_decode_to_what_it_says():
    ex = _doc_examples()
    decoded = {name: parse_message(FrameDecoder().feed(raw)[0]) for name, raw in ex.items()}
    assert decoded["HELLO boot"] == NANO.hello()
    assert decoded["READING"] == Reading(1234, 1_000_000, 598_900, 139, 140, 0)
    assert decoded["STATUS failsafe"] == Status(Status.FAILSAFE, 0, 1, 0, 2_500_000)
    assert decoded["PONG"] == Pong(0x1234, 5)
    assert decoded["MOTOR 50"] == Motor(50)
    assert decoded["PING"] == Ping(0x1234)
    assert decoded["HELLO_REQUEST"] == HelloRequest()
    for name, raw in ex.items():  # and the encoder writes exactly those bytes
        assert decoded[name].encode() == raw, name


# -- messages -------------------------------------------------------------------------------
u16 = st.integers(0, 0xFFFF)
u32 = st.integers(0, 0xFFFFFFFF)
messages = st.one_of(
    st.builds(
        Hello,
        protocol_version=st.integers(0, 255),
        reason=st.sampled_from([Hello.BOOT, Hello.REQUESTED]),
        firmware_version=st.tuples(*(st.integers(0, 255),) * 3),
        samples_per_reading=st.integers(0, 255),
        motor_max=st.integers(0, 255),
        sample_period_us=u32,
        control_period_us=u32,
        failsafe_timeout_us=u32,
        name=st.text(st.characters(min_codepoint=32, max_codepoint=126), max_size=12),
    ),
    st.builds(Reading, u16, u32, st.integers(-(2**31), 2**31 - 1), u16, u16, st.integers(0, 1)),
    st.builds(Status, st.integers(0, 7), st.integers(0, 100), u16, u16, u32),
    st.builds(Pong, u16, u32),
    st.builds(Motor, st.integers(0, 100)),
    st.builds(Ping, u16),
    st.just(HelloRequest()),
)


@FUZZ
@given(messages)
def test_every_message_round_trips_through_the_wire(msg):
    raw = msg.encode()
    assert len(raw) <= MAX_FRAME and crc_ok(raw)
    (frame,) = FrameDecoder().feed(raw)
    assert parse_message(frame) == msg


def test_reading_units_and_flags():
    r = Reading(seq=1, time_us=2, position_um=-101_515, code_a=1023, code_b=1023, flags=1)
    assert r.position == pytest.approx(-0.101515)
    assert r.out_of_range
    s = Status(Status.FAILSAFE | Status.RX_ERROR, 0, 0, 0, 0)
    assert s.failsafe and s.rx_error and not s.sensor_out_of_range


def test_invalid_content_is_a_protocol_error_not_a_message():
    with pytest.raises(ProtocolError, match="unknown message type"):
        parse_message(Frame(0x7F, b""))
    with pytest.raises(ProtocolError, match="READING payload must be 15"):
        parse_message(Frame(MsgType.READING, bytes(14)))
    with pytest.raises(ProtocolError, match="above 100"):
        parse_message(Frame(MsgType.MOTOR, bytes([101])))
    with pytest.raises(ValueError):
        Motor(101)


def test_position_rounds_half_away_from_zero_like_lroundf():
    assert position_to_um(0.5989) == 598_900
    assert position_to_um(0.0000005) == 1
    assert position_to_um(-0.0000005) == -1
    assert position_to_um(-0.101515) == -101_515


# -- the decoder under abuse ------------------------------------------------------------------
def stream_of(msgs) -> bytes:
    return b"".join(m.encode() for m in msgs)


def frames_of(msgs) -> list[Frame]:
    return [FrameDecoder().feed(m.encode())[0] for m in msgs]


@FUZZ
@given(st.lists(messages, max_size=6), st.lists(st.integers(1, 40), max_size=30))
def test_any_chunking_of_the_stream_gives_the_same_frames(msgs, cuts):
    raw = stream_of(msgs)
    dec = FrameDecoder()
    got, pos = [], 0
    for cut in cuts:
        got += dec.feed(raw[pos : pos + cut])
        pos += cut
    got += dec.feed(raw[pos:])
    assert got == frames_of(msgs)
    assert dec.crc_errors == 0 and dec.bytes_skipped == 0


@FUZZ
@given(st.binary(max_size=400))
def test_arbitrary_bytes_never_crash_and_never_yield_a_bad_crc(noise):
    dec = FrameDecoder()
    for frame in dec.feed(noise):
        raw = frame.encode()
        assert raw in noise  # emitted bytes were on the line, CRC included
    assert dec.pending < MAX_FRAME


@FUZZ
@given(
    st.binary(max_size=200).map(lambda b: b.replace(b"\xa5", b"")),
    st.lists(messages, min_size=1, max_size=5),
)
def test_resynchronises_after_garbage(garbage, msgs):
    assert FrameDecoder().feed(garbage + stream_of(msgs)) == frames_of(msgs)


@FUZZ
@given(st.binary(max_size=200), st.lists(messages, min_size=1, max_size=5))
def test_frames_after_any_garbage_come_out_once_the_line_goes_on(garbage, msgs):
    # garbage may hold a false header; once enough bytes follow (here: the frames, then idle
    # zeros), every frame after it is found
    dec = FrameDecoder()
    got = dec.feed(garbage + stream_of(msgs) + bytes(MAX_FRAME))
    want = frames_of(msgs)
    assert got[-len(want) :] == want
    for frame in got[: -len(want)]:
        assert frame.encode() in garbage + stream_of(msgs)


@FUZZ
@given(st.lists(messages, min_size=1, max_size=6), st.data())
def test_truncated_stream_yields_a_prefix_and_completes_later(msgs, data):
    raw = stream_of(msgs)
    cut = data.draw(st.integers(0, len(raw)))
    dec = FrameDecoder()
    head = dec.feed(raw[:cut])
    want = frames_of(msgs)
    assert head == want[: len(head)]
    assert head + dec.feed(raw[cut:]) == want


@FUZZ
@given(st.lists(messages, min_size=1, max_size=6), st.data())
def test_bit_flips_lose_frames_but_never_invent_one(msgs, data):
    raw = bytearray(stream_of(msgs))
    n_flips = data.draw(st.integers(1, 4))
    for _ in range(n_flips):
        bit = data.draw(st.integers(0, len(raw) * 8 - 1))
        raw[bit // 8] ^= 1 << (bit % 8)
    dec = FrameDecoder()
    got = dec.feed(bytes(raw) + bytes(MAX_FRAME))
    want = frames_of(msgs)
    for frame in got:
        assert frame in want, "the decoder produced a frame that was never sent"
    # frames the flips did not touch (and that no damaged header swallowed) still arrive
    assert len(got) >= len(want) - n_flips * 2


def test_a_single_flipped_bit_is_always_caught_by_the_crc():
    raw = Reading(7, 123456, 600_000, 139, 140, 0).encode()
    for bit in range(16, len(raw) * 8):  # every bit after the sync bytes
        bad = bytearray(raw)
        bad[bit // 8] ^= 1 << (bit % 8)
        assert FrameDecoder().feed(bytes(bad) + bytes(MAX_FRAME)) == []


# -- fuzz: random and mutated frames -----------------------------------------------------------
# The C decoder gets the same abuse in firmware/tests/test_protocol.c (test_fuzz_mutated_frames).
raw_frames = st.builds(
    lambda t, p: encode_frame(t, p), st.integers(0, 255), st.binary(max_size=MAX_PAYLOAD)
)
mutation = st.tuples(st.sampled_from(["flip", "insert", "delete", "duplicate"]), st.integers(0))


def mutate(raw: bytes, mutations, data) -> bytes:
    buf = bytearray(raw)
    for kind, where in mutations:
        if not buf:
            break
        at = where % len(buf)
        if kind == "flip":
            buf[at] ^= 1 << data.draw(st.integers(0, 7))
        elif kind == "insert":
            buf.insert(at, data.draw(st.integers(0, 255)))
        elif kind == "delete":
            del buf[at]
        else:
            buf.insert(at, buf[at])
    return bytes(buf)


@FUZZ
@given(
    st.lists(st.tuples(st.binary(max_size=12), raw_frames), max_size=5),
    st.lists(mutation, max_size=6),
    st.lists(messages, min_size=1, max_size=4),
    st.lists(st.integers(1, 40), max_size=12),
    st.data(),
)
def test_mutated_frames_never_crash_never_pass_a_bad_crc_and_the_decoder_resynchronises(
    pieces, mutations, after, cuts, data
):
    line = mutate(b"".join(g + f for g, f in pieces), mutations, data)
    dec = FrameDecoder()
    got, pos = [], 0
    for cut in [*cuts, len(line)]:  # any chunking
        got += dec.feed(line[pos : pos + cut])
        pos += cut
    for frame in got:
        raw = frame.encode()
        assert raw in line and crc_ok(raw)  # its bytes, CRC included, were on the line
        with contextlib.suppress(ProtocolError):  # a message, or a ProtocolError: nothing else
            parse_message(frame)
    assert dec.pending < MAX_FRAME
    # resynchronisation: after one idle frame's worth of zeros, clean frames all come out
    tail = dec.feed(bytes(MAX_FRAME) + stream_of(after))
    assert tail[-len(after) :] == frames_of(after)


@FUZZ
@given(st.binary(min_size=1, max_size=MAX_PAYLOAD + 4), st.integers(0, 255))
def test_any_crc_valid_frame_parses_or_is_a_protocol_error(payload, msg_type):
    frame = Frame(msg_type, payload[:MAX_PAYLOAD])
    try:
        msg = parse_message(frame)
    except ProtocolError:
        return
    assert msg_type == msg.TYPE
    if not isinstance(msg, Hello):  # (a banner's name may hold bytes that are not ASCII)
        assert msg.encode() == frame.encode()  # what parses re-encodes to the same bytes
