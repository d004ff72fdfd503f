"""TensorBoard event files of a training run, written while it trains.

    tensorboard --logdir runs/ppo-CartPole-v1/tensorboard

Scalars, all against environment steps per run:
- `train/NAME`: every update's metric (policy_loss, value_loss, entropy, approx_kl,
  episode_return of the training episodes that ended, ...), the mean over runs; and, with
  several runs, `train_runs/NAME/run_R` for each run;
- `eval/return_mean`, `eval/return_std` (over runs), `eval/return_run_R`.
A resumed run appends a new event file to the same directory.

The file format is TensorFlow's: a sequence of TFRecords (a little-endian uint64 length, the
masked CRC-32C of those 8 bytes, the record, the masked CRC-32C of the record), each record
an `Event` protocol buffer (tensorflow/core/util/event.proto: wall_time = 1, step = 2,
file_version = 3, summary = 5) whose `Summary` holds `Value`s (tag = 1, simple_value = 2),
the first event carrying file_version "brain.Event:2". pgax writes and reads this subset
itself: importing a protocol-buffer library for it cost every run about 0.4 s.
"""

from __future__ import annotations

import itertools
import math
import os
import socket
import struct
import time
import warnings
from pathlib import Path

import numpy as np

# ---- CRC-32C (Castagnoli), as TFRecord frames use it --------------------------------------


def _crc32c_table() -> list[int]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0x82F63B78 if crc & 1 else crc >> 1  # the reflected polynomial
        table.append(crc)
    return table


_CRC32C_TABLE = _crc32c_table()


def crc32c(data: bytes) -> int:
    """CRC-32C of `data` (RFC 3720, appendix B.4: crc32c(b"123456789") == 0xE3069283)."""
    crc = 0xFFFFFFFF
    table = _CRC32C_TABLE
    for byte in data:
        crc = table[(crc ^ byte) & 0xFF] ^ (crc >> 8)
    return crc ^ 0xFFFFFFFF


def masked_crc32c(data: bytes) -> int:
    """TFRecord's masked CRC: the CRC rotated right by 15 bits plus 0xA282EAD8 (mod 2³²)."""
    crc = crc32c(data)
    return (((crc >> 15) | (crc << 17)) + 0xA282EAD8) & 0xFFFFFFFF


def tfrecord(data: bytes) -> bytes:
    length = struct.pack("<Q", len(data))
    return (length + struct.pack("<I", masked_crc32c(length)) + data
            + struct.pack("<I", masked_crc32c(data)))


# ---- the protocol-buffer subset -----------------------------------------------------------

def _varint(value: int) -> bytes:
    value &= (1 << 64) - 1  # int64 fields: negatives as two's complement, ten bytes
    out = bytearray()
    while True:
        low = value & 0x7F
        value >>= 7
        if value:
            out.append(low | 0x80)
        else:
            out.append(low)
            return bytes(out)


def _length_delimited(field: int, payload: bytes) -> bytes:
    return _varint(field << 3 | 2) + _varint(len(payload)) + payload


def encode_event(wall_time: float, step: int = 0, scalars=(), file_version: str | None = None
                 ) -> bytes:
    """An Event holding `scalars` [(tag, value)] as a Summary of simple values."""
    out = b"\x09" + struct.pack("<d", wall_time)  # field 1, 64-bit
    if step:
        out += b"\x10" + _varint(step)  # field 2, varint
    if file_version is not None:
        out += _length_delimited(3, file_version.encode())
    if scalars:
        values = b"".join(
            _length_delimited(1, _length_delimited(1, tag.encode())
                              + b"\x15" + struct.pack("<f", value))  # field 2, 32-bit
            for tag, value in scalars)
        out += _length_delimited(5, values)
    return out


def _fields(data: bytes):
    """(field number, wire type, value) of a protocol-buffer message; unknown fields of any
    wire type are passed over."""
    position = 0
    while position < len(data):
        key, position = _read_varint(data, position)
        field, wire = key >> 3, key & 7
        if wire == 0:
            value, position = _read_varint(data, position)
        elif wire == 1:
            value, position = data[position:position + 8], position + 8
        elif wire == 2:
            length, position = _read_varint(data, position)
            value, position = data[position:position + length], position + length
        elif wire == 5:
            value, position = data[position:position + 4], position + 4
        else:
            raise ValueError(f"wire type {wire} is not one an event file uses")
        yield field, wire, value


def _read_varint(data: bytes, position: int) -> tuple[int, int]:
    value = shift = 0
    while True:
        byte = data[position]
        position += 1
        value |= (byte & 0x7F) << shift
        if not byte & 0x80:
            return value, position
        shift += 7


def decode_event(record: bytes) -> tuple[int, list[tuple[str, float]]]:
    """(step, [(tag, simple_value)]) of an Event record."""
    step, scalars = 0, []
    for field, wire, value in _fields(record):
        if field == 2 and wire == 0:
            step = value - (1 << 64) if value >= 1 << 63 else value
        elif field == 5 and wire == 2:
            for inner, inner_wire, entry in _fields(value):
                if inner != 1 or inner_wire != 2:
                    continue
                tag, number = None, None
                for part, part_wire, content in _fields(entry):
                    if part == 1 and part_wire == 2:
                        tag = content.decode()
                    elif part == 2 and part_wire == 5:
                        number = struct.unpack("<f", content)[0]
                if tag is not None and number is not None:
                    scalars.append((tag, number))
    return step, scalars


_files = itertools.count()


class EventFile:
    """One events.out.tfevents.* file in `directory`, appended to record by record."""

    def __init__(self, directory):
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        # TensorFlow's name (the time, the host), then this process and a count, so that no
        # two writers ever share a file.
        self.path = directory / (f"events.out.tfevents.{int(time.time()):010d}."
                                 f"{socket.gethostname()}.{os.getpid()}.{next(_files)}")
        self._file = open(self.path, "ab")  # closed by close()
        self.write(encode_event(time.time(), file_version="brain.Event:2"))
        self.flush()

    def write(self, event: bytes) -> None:
        self._file.write(tfrecord(event))

    def flush(self) -> None:
        self._file.flush()

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()


class TensorBoardLog:
    """Writes a run's metrics to `directory` as they arrive; `close()` flushes them.

    Each step's scalars go out as one event (one Summary holding every tag): a
    `SummaryWriter.add_scalar` per tag, per run, per update cost a CartPole PPO run of three
    seeds 45 % of its training time."""

    def __init__(self, directory, steps_per_iteration: int, runs: int):
        self.directory = Path(directory)
        self.writer = EventFile(self.directory)
        self.steps_per_iteration = steps_per_iteration
        self.runs = runs

    def _write(self, step: int, scalars: list[tuple[str, float]]) -> None:
        finite = [(tag, value) for tag, value in scalars
                  if math.isfinite(value)]  # NaN: an iteration in which no episode ended
        if finite:
            self.writer.write(encode_event(time.time(), step, finite))

    def iterations(self, first: int, metrics: dict) -> None:
        """Metrics [iterations, runs] of iterations first, first + 1, ..."""
        names = list(metrics)
        table = np.stack([np.asarray(metrics[n], np.float64).reshape(len(metrics[n]), -1)
                          for n in names], axis=1)  # [iterations, metrics, runs]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            means = np.nanmean(table, axis=2).tolist()
        rows = table.tolist()
        for offset in range(len(rows)):
            scalars = [(f"train/{name}", means[offset][i]) for i, name in enumerate(names)]
            if self.runs > 1:
                scalars += [(f"train_runs/{name}/run_{run}", value)
                            for i, name in enumerate(names)
                            for run, value in enumerate(rows[offset][i])]
            self._write((first + offset + 1) * self.steps_per_iteration, scalars)

    def evaluation(self, step: int, returns) -> None:
        """Evaluation returns [runs, episodes] after `step` environment steps per run."""
        per_run = np.asarray(returns, np.float64).reshape(self.runs, -1).mean(axis=1)
        self._write(step, [("eval/return_mean", float(per_run.mean())),
                           ("eval/return_std", float(per_run.std()))]
                    + [(f"eval/return_run_{run}", float(v)) for run, v in enumerate(per_run)])
        self.writer.flush()

    def close(self) -> None:
        self.writer.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def read_scalars(directory) -> dict[str, list[tuple[int, float]]]:
    """{tag: [(step, value), ...]} of every event file in `directory`, in file order, each
    record's CRCs checked; a file cut short (a run killed mid-write) ends at its last whole
    record."""
    scalars: dict[str, list[tuple[int, float]]] = {}
    for path in sorted(Path(directory).glob("events.out.tfevents.*")):
        data = path.read_bytes()
        position = 0
        while position + 12 <= len(data):
            header = data[position:position + 8]
            length = int.from_bytes(header, "little")
            end = position + 12 + length + 4
            if end > len(data):
                break
            record = data[position + 12:position + 12 + length]
            if (int.from_bytes(data[position + 8:position + 12], "little")
                    != masked_crc32c(header)
                    or int.from_bytes(data[end - 4:end], "little") != masked_crc32c(record)):
                raise ValueError(f"{path} is damaged at byte {position}: a record's CRC-32C "
                                 "does not match its contents.")
            position = end
            step, values = decode_event(record)
            for tag, value in values:
                scalars.setdefault(tag, []).append((step, value))
    return scalars
