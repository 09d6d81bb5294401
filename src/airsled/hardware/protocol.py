"""The airsled serial protocol, version 1: frames, CRC, and the seven messages.

The normative description, with byte tables and example frames, is ``docs/protocol.md``; the
firmware's implementation is ``firmware/airsled/protocol.c``. This module mirrors the C code
(the tests compare the two byte for byte).

A frame on the wire, multi-byte fields little-endian::

    A5 5A | LEN | TYPE | PAYLOAD (LEN = 0..32 bytes) | CRC lo | CRC hi

The CRC is CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, not reflected, xorout 0) over LEN,
TYPE and PAYLOAD; its check value is ``crc16_ccitt(b"123456789") == 0x29B1``.

Device to host: :class:`Hello` (the ready banner), :class:`Reading` (one pair-averaged
distance), :class:`Status`, :class:`Pong`. Host to device: :class:`Motor` (0-100),
:class:`Ping`, :class:`HelloRequest`.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from enum import IntEnum
from typing import ClassVar

__all__ = [
    "PROTOCOL_VERSION",
    "SYNC",
    "MAX_PAYLOAD",
    "MAX_FRAME",
    "MsgType",
    "ProtocolError",
    "crc16_ccitt",
    "encode_frame",
    "Frame",
    "FrameDecoder",
    "Hello",
    "Reading",
    "Status",
    "Pong",
    "Motor",
    "Ping",
    "HelloRequest",
    "Message",
    "parse_message",
    "position_to_um",
]

PROTOCOL_VERSION = 1
SYNC0 = 0xA5
SYNC1 = 0x5A
SYNC = bytes((SYNC0, SYNC1))
MAX_PAYLOAD = 32
HEADER_SIZE = 4  # SYNC0 SYNC1 LEN TYPE
CRC_SIZE = 2
MAX_FRAME = HEADER_SIZE + MAX_PAYLOAD + CRC_SIZE


class MsgType(IntEnum):
    """Message types: device to host 0x01-0x0F, host to device 0x10-0x1F."""

    HELLO = 0x01
    READING = 0x02
    STATUS = 0x03
    PONG = 0x04
    MOTOR = 0x10
    PING = 0x11
    HELLO_REQUEST = 0x12


class ProtocolError(ValueError):
    """A CRC-valid frame whose content breaks the protocol (unknown type, wrong length...)."""


# CRC-16/CCITT-FALSE, table-driven (the firmware computes it bit by bit; same result).
def _crc_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return tuple(table)


_CRC_TABLE = _crc_table()


def crc16_ccitt(data: bytes | bytearray | memoryview, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE of ``data``; pass a previous result as ``crc`` to continue."""
    table = _CRC_TABLE
    for byte in data:
        crc = ((crc << 8) & 0xFFFF) ^ table[(crc >> 8) ^ byte]
    return crc


def encode_frame(msg_type: int, payload: bytes = b"") -> bytes:
    """The bytes of one frame carrying ``payload`` (at most :data:`MAX_PAYLOAD` bytes)."""
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"payload of {len(payload)} bytes exceeds the maximum {MAX_PAYLOAD}")
    if not 0 <= msg_type <= 0xFF:
        raise ValueError(f"message type must fit one byte, got {msg_type}")
    body = bytes((len(payload), msg_type)) + bytes(payload)
    crc = crc16_ccitt(body)
    return SYNC + body + bytes((crc & 0xFF, crc >> 8))


@dataclass(frozen=True, slots=True)
class Frame:
    """One CRC-valid frame: its type byte and payload."""

    type: int
    payload: bytes

    def encode(self) -> bytes:
        return encode_frame(self.type, self.payload)


class FrameDecoder:
    """Turns a byte stream into CRC-valid frames, resynchronising after garbage.

    The algorithm is the firmware's (``airsled_decoder_next``): look for ``A5 5A``; read LEN;
    once LEN + 6 bytes are buffered, check the CRC. A candidate that fails (LEN > 32 or a bad
    CRC) loses only its first byte and the rest is scanned again, so a real frame starting
    inside garbage or inside a damaged frame is still found. A frame is never emitted unless
    its CRC matches.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self.crc_errors = 0
        """Candidate frames rejected by the CRC."""
        self.bytes_skipped = 0
        """Bytes dropped while hunting for a frame."""
        self.frames = 0
        """Frames emitted."""

    @property
    def pending(self) -> int:
        """Bytes buffered toward a frame that is not complete yet."""
        return len(self._buf)

    def reset(self) -> None:
        """Forget buffered bytes (counters are kept)."""
        self._buf.clear()

    def feed(self, data: bytes | bytearray | memoryview) -> list[Frame]:
        """Add received bytes; return the frames they complete, in order."""
        buf = self._buf
        buf += data
        frames: list[Frame] = []
        while buf:
            start = buf.find(SYNC0)
            if start < 0:
                self.bytes_skipped += len(buf)
                buf.clear()
                break
            if start:
                self.bytes_skipped += start
                del buf[:start]
            if len(buf) < 2:
                break
            if buf[1] != SYNC1:
                self.bytes_skipped += 1
                del buf[0]
                continue
            if len(buf) < 3:
                break
            length = buf[2]
            if length > MAX_PAYLOAD:
                self.bytes_skipped += 1
                del buf[0]
                continue
            total = HEADER_SIZE + length + CRC_SIZE
            if len(buf) < total:
                break
            received = buf[total - 2] | (buf[total - 1] << 8)
            if crc16_ccitt(memoryview(buf)[2 : HEADER_SIZE + length]) != received:
                self.crc_errors += 1
                self.bytes_skipped += 1
                del buf[0]
                continue
            frames.append(Frame(buf[3], bytes(buf[HEADER_SIZE : HEADER_SIZE + length])))
            del buf[:total]
        self.frames += len(frames)
        return frames


def position_to_um(position_m: float) -> int:
    """Metres to the wire's integer micrometres, rounded half away from zero (C's lroundf)."""
    return int(math.copysign(math.floor(abs(position_m) * 1e6 + 0.5), position_m))


# --------------------------------------------------------------------------------------
# Messages
# --------------------------------------------------------------------------------------
class _Message:
    TYPE: ClassVar[MsgType]

    def payload(self) -> bytes:  # pragma: no cover - overridden
        raise NotImplementedError

    def encode(self) -> bytes:
        """This message as one frame, ready for the wire."""
        return encode_frame(self.TYPE, self.payload())


def _expect_len(frame: Frame, size: int, name: str) -> None:
    if len(frame.payload) != size:
        raise ProtocolError(f"{name} payload must be {size} bytes, got {len(frame.payload)}")


@dataclass(frozen=True, slots=True)
class Hello(_Message):
    """The ready banner: sent once after boot (``reason`` 0) and on request (``reason`` 1)."""

    TYPE: ClassVar[MsgType] = MsgType.HELLO
    BOOT: ClassVar[int] = 0
    REQUESTED: ClassVar[int] = 1
    FIXED_SIZE: ClassVar[int] = 20
    _FMT: ClassVar[struct.Struct] = struct.Struct("<8BIII")

    protocol_version: int
    reason: int
    firmware_version: tuple[int, int, int]
    samples_per_reading: int
    motor_max: int
    sample_period_us: int
    control_period_us: int
    failsafe_timeout_us: int
    name: str
    reserved: int = 0

    def payload(self) -> bytes:
        name = self.name.encode("ascii")
        if len(name) > MAX_PAYLOAD - self.FIXED_SIZE:
            raise ValueError(f"device name {self.name!r} is longer than 12 characters")
        return (
            self._FMT.pack(
                self.protocol_version,
                self.reason,
                *self.firmware_version,
                self.samples_per_reading,
                self.motor_max,
                self.reserved,
                self.sample_period_us,
                self.control_period_us,
                self.failsafe_timeout_us,
            )
            + name
        )

    @classmethod
    def from_frame(cls, frame: Frame) -> Hello:
        if len(frame.payload) < cls.FIXED_SIZE:
            raise ProtocolError(f"HELLO payload must be >= 20 bytes, got {len(frame.payload)}")
        v, reason, ma, mi, pa, spr, mmax, res, sp, cp, fs = cls._FMT.unpack_from(frame.payload)
        name = frame.payload[cls.FIXED_SIZE :].decode("ascii", errors="replace")
        return cls(v, reason, (ma, mi, pa), spr, mmax, sp, cp, fs, name, res)


@dataclass(frozen=True, slots=True)
class Reading(_Message):
    """One pair-averaged distance reading."""

    TYPE: ClassVar[MsgType] = MsgType.READING
    OUT_OF_RANGE: ClassVar[int] = 0x01
    _FMT: ClassVar[struct.Struct] = struct.Struct("<HIiHHB")

    seq: int
    time_us: int
    position_um: int
    code_a: int
    code_b: int
    flags: int = 0

    @property
    def position(self) -> float:
        """The pair average in metres along the track."""
        return self.position_um * 1e-6

    @property
    def out_of_range(self) -> bool:
        """A sample of the pair was outside the sensor's valid range (no reflection, too near)."""
        return bool(self.flags & self.OUT_OF_RANGE)

    def payload(self) -> bytes:
        return self._FMT.pack(
            self.seq, self.time_us, self.position_um, self.code_a, self.code_b, self.flags
        )

    @classmethod
    def from_frame(cls, frame: Frame) -> Reading:
        _expect_len(frame, cls._FMT.size, "READING")
        return cls(*cls._FMT.unpack(frame.payload))


@dataclass(frozen=True, slots=True)
class Status(_Message):
    """Failsafe, sensor range and error counters; sent every 250 ms and when failsafe changes."""

    TYPE: ClassVar[MsgType] = MsgType.STATUS
    FAILSAFE: ClassVar[int] = 0x01
    SENSOR_RANGE: ClassVar[int] = 0x02
    RX_ERROR: ClassVar[int] = 0x04
    _FMT: ClassVar[struct.Struct] = struct.Struct("<BBHHI")

    flags: int
    motor: int
    failsafe_trips: int
    rx_errors: int
    time_us: int

    @property
    def failsafe(self) -> bool:
        """The motor is held at 0: no valid MOTOR command within the failsafe timeout."""
        return bool(self.flags & self.FAILSAFE)

    @property
    def sensor_out_of_range(self) -> bool:
        return bool(self.flags & self.SENSOR_RANGE)

    @property
    def rx_error(self) -> bool:
        return bool(self.flags & self.RX_ERROR)

    def payload(self) -> bytes:
        return self._FMT.pack(
            self.flags, self.motor, self.failsafe_trips, self.rx_errors, self.time_us
        )

    @classmethod
    def from_frame(cls, frame: Frame) -> Status:
        _expect_len(frame, cls._FMT.size, "STATUS")
        return cls(*cls._FMT.unpack(frame.payload))


@dataclass(frozen=True, slots=True)
class Pong(_Message):
    """Answer to :class:`Ping`: the nonce echoed, with the device time."""

    TYPE: ClassVar[MsgType] = MsgType.PONG
    _FMT: ClassVar[struct.Struct] = struct.Struct("<HI")

    nonce: int
    time_us: int

    def payload(self) -> bytes:
        return self._FMT.pack(self.nonce, self.time_us)

    @classmethod
    def from_frame(cls, frame: Frame) -> Pong:
        _expect_len(frame, cls._FMT.size, "PONG")
        return cls(*cls._FMT.unpack(frame.payload))


@dataclass(frozen=True, slots=True)
class Motor(_Message):
    """Motor command 0-100; each valid one also feeds the device's failsafe."""

    TYPE: ClassVar[MsgType] = MsgType.MOTOR
    MAX: ClassVar[int] = 100

    value: int

    def __post_init__(self) -> None:
        if not 0 <= self.value <= self.MAX:
            raise ValueError(f"motor value must be in 0..{self.MAX}, got {self.value}")

    def payload(self) -> bytes:
        return bytes((self.value,))

    @classmethod
    def from_frame(cls, frame: Frame) -> Motor:
        _expect_len(frame, 1, "MOTOR")
        if frame.payload[0] > cls.MAX:
            raise ProtocolError(f"MOTOR value {frame.payload[0]} is above {cls.MAX}")
        return cls(frame.payload[0])


@dataclass(frozen=True, slots=True)
class Ping(_Message):
    """Liveness check; the device answers :class:`Pong` with the same nonce."""

    TYPE: ClassVar[MsgType] = MsgType.PING
    _FMT: ClassVar[struct.Struct] = struct.Struct("<H")

    nonce: int

    def payload(self) -> bytes:
        return self._FMT.pack(self.nonce)

    @classmethod
    def from_frame(cls, frame: Frame) -> Ping:
        _expect_len(frame, 2, "PING")
        return cls(*cls._FMT.unpack(frame.payload))


@dataclass(frozen=True, slots=True)
class HelloRequest(_Message):
    """Ask the device to send :class:`Hello` again (``reason`` 1)."""

    TYPE: ClassVar[MsgType] = MsgType.HELLO_REQUEST

    def payload(self) -> bytes:
        return b""

    @classmethod
    def from_frame(cls, frame: Frame) -> HelloRequest:
        _expect_len(frame, 0, "HELLO_REQUEST")
        return cls()


Message = Hello | Reading | Status | Pong | Motor | Ping | HelloRequest

_BY_TYPE: dict[int, type[Message]] = {
    MsgType.HELLO: Hello,
    MsgType.READING: Reading,
    MsgType.STATUS: Status,
    MsgType.PONG: Pong,
    MsgType.MOTOR: Motor,
    MsgType.PING: Ping,
    MsgType.HELLO_REQUEST: HelloRequest,
}


def parse_message(frame: Frame) -> Message:
    """The message a frame carries; :class:`ProtocolError` for an unknown type or bad length."""
    cls = _BY_TYPE.get(frame.type)
    if cls is None:
        raise ProtocolError(f"unknown message type 0x{frame.type:02x}")
    return cls.from_frame(frame)
