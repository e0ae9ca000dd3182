"""A minimal TensorBoard event-file writer for scalars (no tensorboard package needed).

The workspace's pinned packages have no ``tensorboard``, which ``torch.utils.tensorboard``
imports, so the run folder's ``tb/events.out.tfevents.*`` files are written here: TFRecord
framing (length, masked CRC-32C of the length, the record, masked CRC-32C of the record) around
``tensorflow.Event`` protobufs with ``Summary.Value.simple_value`` scalars, encoded by hand
(fields: Event.wall_time = 1 double, step = 2 int64, file_version = 3 string, summary = 5;
Summary.value = 1; Value.tag = 1 string, simple_value = 2 float). ``tensorboard --logdir runs``
reads them. :func:`read_scalars` reads them back (tests, quick looks).
"""

from __future__ import annotations

import os
import socket
import struct
import time
from collections.abc import Iterator, Mapping
from pathlib import Path


def _crc32c_table() -> list[int]:
    poly, table = 0x82F63B78, []
    for i in range(256):
        c = i
        for _ in range(8):
            c = (c >> 1) ^ poly if c & 1 else c >> 1
        table.append(c)
    return table


_TABLE = _crc32c_table()


def crc32c(data: bytes) -> int:
    """CRC-32C (Castagnoli), as TFRecord uses; crc32c(b"123456789") == 0xE3069283."""
    c = 0xFFFFFFFF
    for b in data:
        c = _TABLE[(c ^ b) & 0xFF] ^ (c >> 8)
    return c ^ 0xFFFFFFFF


def _masked_crc(data: bytes) -> int:
    c = crc32c(data)
    return (((c >> 15) | (c << 17)) + 0xA282EAD8) & 0xFFFFFFFF


def _varint(value: int) -> bytes:
    out = bytearray()
    v = value & 0xFFFFFFFFFFFFFFFF
    while True:
        b = v & 0x7F
        v >>= 7
        if v:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


def _field_bytes(number: int, payload: bytes) -> bytes:
    return _varint((number << 3) | 2) + _varint(len(payload)) + payload


def _event(wall_time: float, step: int, body: bytes) -> bytes:
    return b"\x09" + struct.pack("<d", wall_time) + b"\x10" + _varint(int(step)) + body


def _scalar_value(tag: str, value: float) -> bytes:
    return _field_bytes(1, tag.encode()) + b"\x15" + struct.pack("<f", float(value))


def _record(data: bytes) -> bytes:
    header = struct.pack("<Q", len(data))
    return (
        header
        + struct.pack("<I", _masked_crc(header))
        + data
        + struct.pack("<I", _masked_crc(data))
    )


class EventWriter:
    """Append scalar summaries to a new event file in ``logdir`` (flushed per call)."""

    def __init__(self, logdir: str | os.PathLike[str]) -> None:
        self.logdir = Path(logdir)
        self.logdir.mkdir(parents=True, exist_ok=True)
        name = f"events.out.tfevents.{int(time.time())}.{socket.gethostname()}.{os.getpid()}.0"
        self.path = self.logdir / name
        self._file = self.path.open("ab")
        version = _field_bytes(3, b"brain.Event:2")
        self._file.write(_record(_event(time.time(), 0, version)))
        self._file.flush()

    def add_scalars(self, step: int, scalars: Mapping[str, float]) -> None:
        """One event at ``step`` with every (tag, value) of ``scalars``."""
        summary = b"".join(_field_bytes(1, _scalar_value(t, v)) for t, v in scalars.items())
        self._file.write(_record(_event(time.time(), step, _field_bytes(5, summary))))
        self._file.flush()

    def close(self) -> None:
        self._file.close()


def _read_varint(buf: bytes, i: int) -> tuple[int, int]:
    shift = value = 0
    while True:
        b = buf[i]
        i += 1
        value |= (b & 0x7F) << shift
        shift += 7
        if not b & 0x80:
            return value, i


def _fields(buf: bytes) -> Iterator[tuple[int, int, bytes | int]]:
    i = 0
    while i < len(buf):
        key, i = _read_varint(buf, i)
        num, wire = key >> 3, key & 7
        if wire == 0:
            v, i = _read_varint(buf, i)
            yield num, wire, v
        elif wire == 1:
            yield num, wire, buf[i : i + 8]
            i += 8
        elif wire == 5:
            yield num, wire, buf[i : i + 4]
            i += 4
        elif wire == 2:
            n, i = _read_varint(buf, i)
            yield num, wire, buf[i : i + n]
            i += n
        else:
            raise ValueError(f"unsupported protobuf wire type {wire}")


def read_scalars(path: str | os.PathLike[str]) -> list[tuple[int, str, float]]:
    """(step, tag, value) of every scalar in an event file; CRCs are checked."""
    data = Path(path).read_bytes()
    out, i = [], 0
    while i < len(data):
        header = data[i : i + 8]
        (n,) = struct.unpack("<Q", header)
        if struct.unpack("<I", data[i + 8 : i + 12])[0] != _masked_crc(header):
            raise ValueError(f"{path}: bad length CRC at byte {i}")
        rec = data[i + 12 : i + 12 + n]
        if struct.unpack("<I", data[i + 12 + n : i + 16 + n])[0] != _masked_crc(rec):
            raise ValueError(f"{path}: bad record CRC at byte {i}")
        i += 16 + n
        step = 0
        for num, _, val in _fields(rec):
            if num == 2:
                step = int(val)  # type: ignore[arg-type]
            elif num == 5:
                for _, _, value in _fields(val):  # type: ignore[arg-type]
                    tag, scalar = "", 0.0
                    for vn, _, vv in _fields(value):  # type: ignore[arg-type]
                        if vn == 1:
                            tag = bytes(vv).decode()  # type: ignore[arg-type]
                        elif vn == 2:
                            scalar = struct.unpack("<f", vv)[0]  # type: ignore[arg-type]
                    out.append((step, tag, scalar))
    return out
