"""Training logs without dependencies: TensorBoard event files and CSV files.

The trainer logs scalars under fixed namespaces (``charts/``, ``losses/``, ``eval/``) to both a
TensorBoard event file (:class:`TensorBoardWriter`) and a CSV file (:class:`CSVLogger`). Neither
needs the ``tensorboard`` or ``protobuf`` packages; TensorBoard is only needed to *view* the logs.

Event file format
-----------------
An event file is a sequence of TFRecord records, each::

    uint64  length            little-endian, the number of data bytes
    uint32  masked_crc32c(length bytes)
    bytes   data[length]      one serialized ``tensorflow.Event`` protobuf message
    uint32  masked_crc32c(data)

with ``masked_crc32c(b) = ((c >> 15) | (c << 17)) + 0xa282ead8  (mod 2**32)``, ``c = crc32c(b)``
(CRC-32C, Castagnoli, reflected polynomial 0x82F63B78; ``crc32c(b"123456789") == 0xE3069283``).

The subset of ``Event`` written here (field number, protobuf wire type)::

    Event:   1 wall_time    double   (fixed64)   seconds since the epoch
             2 step         int64    (varint)    negative steps as 64-bit two's complement
             3 file_version string   (length)    "brain.Event:2", only in the first record
             5 summary      Summary  (length)
    Summary: 1 value        repeated Value (length)
    Value:   1 tag          string   (length)    UTF-8
             2 simple_value float    (fixed32)   float32: values beyond its range become ±inf

:func:`read_events` reads these files back, verifying both CRCs of every record, and reads other
writers' scalar files too: it skips fields it does not know, and besides ``simple_value`` it takes
one-element numeric ``tensor`` values (how TensorFlow 2's ``tf.summary.scalar`` stores a scalar).

CSV files
---------
One header row, then one row per :meth:`CSVLogger.log` call, flushed at once, so a crashed run
leaves every row it logged. To resume a run from a checkpoint, drop the rows logged after it with
:func:`truncate_csv_after`, then reopen the file with ``CSVLogger(path, append=True)``.

Resuming a run
--------------
:func:`prepare_run_dir` makes (or, with ``resume``, reopens) a run's directory and removes the
temporary files a killed write left in it (:func:`remove_stale_temporaries`).
:func:`truncate_events_after` does for the event files what :func:`truncate_csv_after` does for
the CSV files: the steps a killed run logged after its last checkpoint are dropped, so that the
resumed run, which logs them again in a file of its own, leaves each step in ``tb/`` once.
:func:`check_resume_options` refuses a resume with other options.

Errors a user causes
--------------------
Commands catch :data:`USER_ERRORS` and report them with :func:`fail`: ``prog: error: …`` on one
line, exit status 2.
"""

from __future__ import annotations

import argparse
import csv
import io
import math
import os
import socket
import struct
import time
from pathlib import Path
from typing import Any, Iterator, Mapping, NoReturn

from crowdnav_mz.files import write_atomically

__all__ = ["TensorBoardWriter", "read_events", "truncate_events_after", "CSVLogger",
           "truncate_csv_after", "crc32c", "prepare_run_dir", "remove_stale_temporaries",
           "check_resume_options", "USER_ERRORS", "fail"]

FILE_VERSION = "brain.Event:2"
CRC32C_POLY_REFLECTED = 0x82F63B78
CRC_MASK_DELTA = 0xA282EAD8
UINT32 = 0xFFFFFFFF
UINT64 = 0xFFFFFFFFFFFFFFFF
INT64_MIN, INT64_MAX = -(1 << 63), (1 << 63) - 1
FLOAT32_MAX = 3.4028234663852886e38
# A record's framing around its data: 8 length bytes, 4 CRC bytes, and 4 more after the data.
HEADER_BYTES, FOOTER_BYTES = 12, 4
# Data of a record read back is never larger than this; a bigger length is a corrupt file.
MAX_RECORD_BYTES = 1 << 30

# Protobuf wire types.
VARINT, FIXED64, LENGTH_DELIMITED, FIXED32 = 0, 1, 2, 5


# --- CRC-32C ---------------------------------------------------------------------------------


def _crc32c_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = (crc >> 1) ^ CRC32C_POLY_REFLECTED if crc & 1 else crc >> 1
        table.append(crc)
    return tuple(table)


_CRC32C_TABLE = _crc32c_table()


def crc32c(data: bytes) -> int:
    """CRC-32C (Castagnoli) of ``data``, table-driven; ``crc32c(b"123456789") == 0xE3069283``."""
    crc = UINT32
    table = _CRC32C_TABLE
    for byte in data:
        crc = table[(crc ^ byte) & 0xFF] ^ (crc >> 8)
    return crc ^ UINT32


def _masked_crc32c(data: bytes) -> int:
    crc = crc32c(data)
    return (((crc >> 15) | (crc << 17)) + CRC_MASK_DELTA) & UINT32


# --- protobuf encoding (exactly the fields of the module docstring) --------------------------


def _varint(value: int) -> bytes:
    value &= UINT64  # int64 two's complement: a negative value takes ten bytes
    out = bytearray()
    while value > 0x7F:
        out.append((value & 0x7F) | 0x80)
        value >>= 7
    out.append(value)
    return bytes(out)


def _key(field: int, wire_type: int) -> bytes:
    return _varint((field << 3) | wire_type)


def _length_delimited(field: int, payload: bytes) -> bytes:
    return _key(field, LENGTH_DELIMITED) + _varint(len(payload)) + payload


def _float32_bytes(value: float) -> bytes:
    """``value`` as a little-endian float32; finite values beyond float32's range become ±inf."""
    if math.isfinite(value) and abs(value) > FLOAT32_MAX:
        value = math.copysign(math.inf, value)
    return struct.pack("<f", value)


def _encode_value(tag: str, value: float) -> bytes:
    return _length_delimited(1, tag.encode("utf-8")) + _key(2, FIXED32) + _float32_bytes(value)


def _encode_event(
    wall_time: float,
    step: int,
    file_version: str | None = None,
    scalars: Mapping[str, float] | None = None,
) -> bytes:
    out = _key(1, FIXED64) + struct.pack("<d", wall_time) + _key(2, VARINT) + _varint(step)
    if file_version is not None:
        out += _length_delimited(3, file_version.encode("utf-8"))
    if scalars:
        summary = b"".join(_length_delimited(1, _encode_value(t, v)) for t, v in scalars.items())
        out += _length_delimited(5, summary)
    return out


def _frame_record(data: bytes) -> bytes:
    length = struct.pack("<Q", len(data))
    return (
        length
        + struct.pack("<I", _masked_crc32c(length))
        + data
        + struct.pack("<I", _masked_crc32c(data))
    )


# --- protobuf decoding -----------------------------------------------------------------------


class _DecodeError(Exception):
    pass


def _read_varint(buf: bytes, pos: int) -> tuple[int, int]:
    result, shift = 0, 0
    while True:
        if pos >= len(buf):
            raise _DecodeError("varint runs past the end of its message")
        byte = buf[pos]
        pos += 1
        result |= (byte & 0x7F) << shift
        if not byte & 0x80:
            return result & UINT64, pos
        shift += 7
        if shift >= 70:
            raise _DecodeError("varint longer than ten bytes")


def _fields(buf: bytes) -> Iterator[tuple[int, int, Any]]:
    """Yield ``(field number, wire type, value)``: an int for varints, bytes for the others."""
    pos = 0
    while pos < len(buf):
        key, pos = _read_varint(buf, pos)
        field, wire_type = key >> 3, key & 7
        if wire_type == VARINT:
            value, pos = _read_varint(buf, pos)
        elif wire_type in (FIXED64, FIXED32):
            size = 8 if wire_type == FIXED64 else 4
            value, pos = buf[pos : pos + size], pos + size
        elif wire_type == LENGTH_DELIMITED:
            size, pos = _read_varint(buf, pos)
            value, pos = buf[pos : pos + size], pos + size
        else:
            raise _DecodeError(f"unsupported wire type {wire_type} (field {field})")
        if pos > len(buf):
            raise _DecodeError(f"field {field} runs past the end of its message")
        yield field, wire_type, value


def _int64(value: int) -> int:
    return value - (1 << 64) if value > INT64_MAX else value


# TensorProto: dtype -> (struct format of one element, field of its repeated values), for
# DT_FLOAT (float_val), DT_DOUBLE (double_val), DT_INT32 (int_val), DT_INT64 (int64_val).
_TENSOR_DTYPES = {1: ("<f", 5), 2: ("<d", 6), 3: ("<i", 7), 9: ("<q", 10)}


def _tensor_scalar(buf: bytes) -> float | None:
    """The element of a one-element float/double/int32/int64 ``TensorProto``, else None."""
    dtype, content, repeated = 0, b"", []
    for field, wire_type, value in _fields(buf):
        if field == 1 and wire_type == VARINT:
            dtype = value
        elif field == 4 and wire_type == LENGTH_DELIMITED:
            content = value
        elif field in (5, 6, 7, 10):
            repeated.append((field, wire_type, value))
    if dtype not in _TENSOR_DTYPES:
        return None
    fmt, values_field = _TENSOR_DTYPES[dtype]
    if content:
        return struct.unpack(fmt, content)[0] if len(content) == struct.calcsize(fmt) else None
    elements: list[float] = []
    for field, wire_type, value in repeated:
        if field != values_field:
            continue
        if wire_type in (FIXED32, FIXED64):
            elements.append(struct.unpack(fmt, value)[0])
        elif wire_type == VARINT:
            elements.append(_int64(value))
        elif fmt in ("<f", "<d"):  # packed floats or doubles
            elements.extend(x for (x,) in struct.iter_unpack(fmt, value))
        else:  # packed varints
            pos = 0
            while pos < len(value):
                element, pos = _read_varint(value, pos)
                elements.append(_int64(element))
    return float(elements[0]) if len(elements) == 1 else None


def _decode_value(buf: bytes) -> tuple[str | None, float | None]:
    tag, scalar = None, None
    for field, wire_type, value in _fields(buf):
        if field == 1 and wire_type == LENGTH_DELIMITED:
            tag = value.decode("utf-8")
        elif field == 2 and wire_type == FIXED32:
            scalar = struct.unpack("<f", value)[0]
        elif field == 8 and wire_type == LENGTH_DELIMITED:
            scalar = _tensor_scalar(value)
    return tag, scalar


def _decode_event(buf: bytes) -> dict[str, Any]:
    event: dict[str, Any] = {"wall_time": 0.0, "step": 0, "file_version": None, "scalars": {}}
    for field, wire_type, value in _fields(buf):
        if field == 1 and wire_type == FIXED64:
            event["wall_time"] = struct.unpack("<d", value)[0]
        elif field == 2 and wire_type == VARINT:
            event["step"] = _int64(value)
        elif field == 3 and wire_type == LENGTH_DELIMITED:
            event["file_version"] = value.decode("utf-8")
        elif field == 5 and wire_type == LENGTH_DELIMITED:
            for summary_field, summary_wire, summary_value in _fields(value):
                if summary_field == 1 and summary_wire == LENGTH_DELIMITED:
                    tag, scalar = _decode_value(summary_value)
                    if tag is not None and scalar is not None:
                        event["scalars"][tag] = scalar
    return event


# --- TensorBoard event files -----------------------------------------------------------------


class TensorBoardWriter:
    """Write scalars to a new TensorBoard event file in ``log_dir``.

    The file is ``events.out.tfevents.<int(time)>.<hostname>.<pid><filename_suffix>``; if that
    name is taken (two writers in one directory within a second), ``.1``, ``.2``, … is inserted
    before the suffix. Its path is :attr:`path`. The first record holds only
    ``file_version = "brain.Event:2"``.

    Records are buffered and written at the latest ``flush_secs`` after an earlier write, on
    :meth:`flush` and on :meth:`close`, so TensorBoard shows a running job's curves.
    Values are stored as float32 (as TensorBoard's ``simple_value``); NaN and ±inf are kept.
    """

    def __init__(
        self, log_dir: str | os.PathLike, filename_suffix: str = "", *, flush_secs: float = 10.0
    ) -> None:
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.flush_secs = flush_secs
        stem = f"events.out.tfevents.{int(time.time())}.{socket.gethostname()}.{os.getpid()}"
        for attempt in range(1000):
            name = stem + (f".{attempt}" if attempt else "") + filename_suffix
            try:
                self._file = open(self.log_dir / name, "xb")
                break
            except FileExistsError:
                continue
        else:
            raise FileExistsError(f"no free event file name {stem}.N{filename_suffix} in {log_dir}")
        self.path = self.log_dir / name
        self._last_flush = time.monotonic()
        self._write(_encode_event(time.time(), 0, file_version=FILE_VERSION))
        self.flush()

    def add_scalar(self, tag: str, value: float, step: int, wall_time: float | None = None) -> None:
        """Log one scalar ``value`` under ``tag`` at ``step`` (``wall_time``: now by default)."""
        self.add_scalars({tag: value}, step, wall_time)

    def add_scalars(
        self, values: Mapping[str, float], step: int, wall_time: float | None = None
    ) -> None:
        """Log several scalars, ``{tag: value}``, at one ``step`` as one event."""
        scalars = {}
        for tag, value in values.items():
            if not isinstance(tag, str) or not tag:
                raise ValueError(f"a tag must be a non-empty str, got {tag!r}")
            scalars[tag] = float(value)
        step = int(step)
        if not INT64_MIN <= step <= INT64_MAX:
            raise ValueError(f"step {step} does not fit in int64")
        wall_time = time.time() if wall_time is None else float(wall_time)
        self._write(_encode_event(wall_time, step, scalars=scalars))
        if time.monotonic() - self._last_flush >= self.flush_secs:
            self.flush()

    def _write(self, data: bytes) -> None:
        if self._file.closed:
            raise ValueError(f"{self.path} is closed")
        self._file.write(_frame_record(data))

    def flush(self) -> None:
        """Write the buffered records to the file."""
        if not self._file.closed:
            self._file.flush()
        self._last_flush = time.monotonic()

    def close(self) -> None:
        """Flush and close the file; closing again does nothing."""
        self.flush()
        self._file.close()

    def __enter__(self) -> TensorBoardWriter:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def _records(blob: bytes, path: str | os.PathLike,
             tail_ok: bool = False) -> Iterator[tuple[int, int, bytes]]:
    """Yield ``(offset, end, data)`` of each record of an event file's bytes, both CRCs verified
    (``ValueError`` naming the byte offset otherwise). With ``tail_ok`` an incomplete last record
    — what a process killed in the middle of a write leaves — ends the file instead."""
    offset = 0
    while offset < len(blob):
        header = blob[offset : offset + HEADER_BYTES]
        if len(header) < HEADER_BYTES:
            if tail_ok:
                return
            raise ValueError(f"{path}: truncated record header at byte offset {offset}")
        length_bytes, length_crc = header[:8], struct.unpack("<I", header[8:])[0]
        if _masked_crc32c(length_bytes) != length_crc:
            raise ValueError(
                f"{path}: corrupt record length (CRC mismatch) at byte offset {offset}"
            )
        (length,) = struct.unpack("<Q", length_bytes)
        if length > MAX_RECORD_BYTES:
            raise ValueError(f"{path}: implausible record length {length} at byte offset {offset}")
        end = offset + HEADER_BYTES + length + FOOTER_BYTES
        if end > len(blob):
            if tail_ok:
                return
            raise ValueError(
                f"{path}: truncated record at byte offset {offset} "
                f"(needs {end - offset} bytes, {len(blob) - offset} left)"
            )
        data = blob[offset + HEADER_BYTES : end - FOOTER_BYTES]
        if _masked_crc32c(data) != struct.unpack("<I", blob[end - FOOTER_BYTES : end])[0]:
            raise ValueError(f"{path}: corrupt record data (CRC mismatch) at byte offset {offset}")
        yield offset, end, data
        offset = end


def _decode_record(data: bytes, path: str | os.PathLike, offset: int) -> dict[str, Any]:
    try:
        return _decode_event(data)
    except (_DecodeError, UnicodeDecodeError, struct.error) as error:
        raise ValueError(f"{path}: malformed Event at byte offset {offset}: {error}") from None


def read_events(path: str | os.PathLike) -> list[dict[str, Any]]:
    """Decode every record of an event file, in order.

    Each event is ``{"wall_time": float, "step": int, "file_version": str | None,
    "scalars": {tag: float}}`` (``scalars`` is empty for events without scalar values). Both CRCs
    of each record are verified; a corrupt or truncated record raises ``ValueError`` naming the
    byte offset at which the record starts.
    """
    blob = Path(path).read_bytes()
    return [_decode_record(data, path, offset) for offset, _, data in _records(blob, path)]


EVENT_FILE_GLOB = "events.out.tfevents.*"


def truncate_events_after(log_dir: str | os.PathLike, last_step: int) -> None:
    """Drop the events whose step is greater than ``last_step`` from every event file in
    ``log_dir`` (TensorBoard's *purge step*, done to the files themselves).

    For ``--resume``: a killed run's event file holds the steps it logged after its last
    checkpoint, which the resumed run logs again into a file of its own; after this each step
    is in the directory once, for TensorBoard and for :func:`read_events` alike. Events without
    scalars (the ``file_version`` header) are kept; an incomplete last record (the write the
    kill interrupted) is dropped. A file is rewritten atomically, and only if it changes; a
    corrupt record raises ``ValueError`` naming the file and leaves it untouched.
    """
    log_dir = Path(log_dir)
    if not log_dir.is_dir():
        return
    for path in sorted(log_dir.glob(EVENT_FILE_GLOB)):
        if not path.is_file() or path.name.endswith(".tmp"):
            continue
        blob = path.read_bytes()
        kept, dropped, end = [], 0, 0
        for offset, end, data in _records(blob, path, tail_ok=True):
            event = _decode_record(data, path, offset)
            if not event["scalars"] or event["step"] <= last_step:
                kept.append(blob[offset:end])
            else:
                dropped += 1
        if dropped or end < len(blob):
            _replace_atomically(path, b"".join(kept))


def _replace_atomically(path: Path, content: bytes) -> None:
    write_atomically(path, lambda file: file.write(content))


# --- CSV -------------------------------------------------------------------------------------

_CSV_FORMAT = {"lineterminator": "\n"}


def _read_header(path: Path) -> list[str] | None:
    """The header row of the CSV file at ``path``; None when it is missing or empty."""
    if not path.exists():
        return None
    with open(path, newline="", encoding="utf-8") as file:
        return next(csv.reader(file), None)


class CSVLogger:
    """Write rows to a CSV file, one header row first, each row flushed as it is logged.

    ``fieldnames`` fixes the columns; without it they are the keys of the first row logged.
    ``append=False`` starts a new file (replacing any file at ``path``). ``append=True``, for a
    resumed run, keeps the rows already in the file and reuses its header: ``fieldnames``, when
    given, must name the same columns (in any order) or ``ValueError`` names the difference. If
    the file is missing or empty, ``append=True`` starts it as ``append=False`` would.
    """

    def __init__(
        self, path: str | os.PathLike, fieldnames: list[str] | None = None, append: bool = False
    ) -> None:
        self.path = Path(path)
        if fieldnames is not None and len(set(fieldnames)) != len(fieldnames):
            raise ValueError(f"{self.path}: repeated field names in {fieldnames}")
        header = _read_header(self.path) if append else None
        if header is not None and fieldnames is not None and set(header) != set(fieldnames):
            missing = [name for name in fieldnames if name not in header]
            extra = [name for name in header if name not in fieldnames]
            raise ValueError(
                f"{self.path}: header {header} does not match fieldnames {fieldnames} "
                f"(not in the file: {missing}; only in the file: {extra})"
            )
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if header is not None:
            self.fieldnames: list[str] | None = header
            self._file = open(self.path, "a", newline="", encoding="utf-8")
            if not _ends_with_newline(self.path):  # keep a last line a crash left unfinished apart
                self._file.write("\n")
        else:
            self.fieldnames = list(fieldnames) if fieldnames is not None else None
            self._file = open(self.path, "w", newline="", encoding="utf-8")
        self._writer: csv.DictWriter | None = None
        if header is None and self.fieldnames is not None:
            self._start_writer(write_header=True)
        elif header is not None:
            self._start_writer(write_header=False)

    def _start_writer(self, write_header: bool) -> None:
        self._writer = csv.DictWriter(self._file, fieldnames=self.fieldnames, **_CSV_FORMAT)
        if write_header:
            self._writer.writeheader()
            self._file.flush()

    def log(self, row: Mapping[str, Any]) -> None:
        """Write one row and flush it; columns it lacks are left empty, unknown keys are errors."""
        if self._file.closed:
            raise ValueError(f"{self.path} is closed")
        if self._writer is None:
            self.fieldnames = list(row)
            self._start_writer(write_header=True)
        unknown = [key for key in row if key not in self.fieldnames]
        if unknown:
            raise ValueError(f"{self.path}: unknown keys {unknown} (columns: {self.fieldnames})")
        self._writer.writerow(row)
        self._file.flush()

    def close(self) -> None:
        """Close the file; closing again does nothing."""
        self._file.close()

    def __enter__(self) -> CSVLogger:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def _ends_with_newline(path: Path) -> bool:
    with open(path, "rb") as file:
        file.seek(0, os.SEEK_END)
        if file.tell() == 0:
            return True
        file.seek(-1, os.SEEK_END)
        return file.read(1) == b"\n"


def truncate_csv_after(path: str | os.PathLike, column: str, last_value: float) -> None:
    """Drop the rows whose ``column`` is greater than ``last_value``, keeping header and order.

    For ``--resume``: the rows logged after the last checkpoint are dropped before logging
    resumes. The file is rewritten atomically (a temporary file in the same directory, then
    ``os.replace``). A missing ``column``, or a row whose ``column`` is empty or not a number,
    raises ``ValueError`` and leaves the file untouched.
    """
    path = Path(path)
    with open(path, newline="", encoding="utf-8") as file:
        rows = list(csv.reader(file))
    if not rows:
        return
    header, body = rows[0], rows[1:]
    if column not in header:
        raise ValueError(f"{path}: no column {column!r} in header {header}")
    index = header.index(column)
    kept = []
    for line, row in enumerate(body, start=2):
        if not row:  # a blank line
            continue
        try:
            value = float(row[index])
        except (IndexError, ValueError):
            cell = row[index] if index < len(row) else None
            raise ValueError(f"{path}: line {line} has no number in {column!r}: {cell!r}") from None
        if not value > last_value:
            kept.append(row)
    text = io.StringIO(newline="")
    writer = csv.writer(text, **_CSV_FORMAT)
    writer.writerow(header)
    writer.writerows(kept)
    _replace_atomically(path, text.getvalue().encode("utf-8"))


# --- run directories -------------------------------------------------------------------------


def prepare_run_dir(out: str | os.PathLike, resume: bool) -> Path:
    """Create a training run's output directory; a non-empty one without ``resume`` is an error
    (``FileExistsError``), so that a new run never mixes its files with an old one's, and so is
    an ``out`` that names a file. With ``resume``, the temporary files (``*.tmp``) that a write
    killed half-way left in the directory and in its ``tb/`` are removed
    (:func:`remove_stale_temporaries`)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"output directory {str(out)!r} is a file, not a directory; choose"
                              " another --out")
    if out.is_dir() and resume:
        remove_stale_temporaries(out)
    if out.is_dir() and any(out.iterdir()) and not resume:
        raise FileExistsError(f"output directory {str(out)!r} is not empty; pass --resume to continue"
                              " the run in it, or choose another --out")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise FileExistsError(f"cannot create output directory {str(out)!r}:"
                              f" {exc.strerror or exc}") from None
    return out


def remove_stale_temporaries(run_dir: str | os.PathLike) -> list[Path]:
    """Remove the ``*.tmp`` files in a run directory and in its ``tb/``: every file of a run is
    written to a temporary file first and renamed over its target, so one still there is what a
    write killed half-way left. Returns the files removed. Call it only while no process writes
    to the run."""
    run_dir = Path(run_dir)
    removed = []
    for folder in (run_dir, run_dir / "tb"):
        if not folder.is_dir():
            continue
        for path in sorted(folder.glob("*.tmp")):           # hidden ones (".train.csv.…") too
            if path.is_file():
                path.unlink()
                removed.append(path)
    return removed


def check_resume_options(saved: Mapping[str, Any], current: Mapping[str, Any], out: Path,
                         options_key: str | None = None, fallback: str = "other settings") -> None:
    """``ValueError`` naming the options in which a run being resumed (its saved configuration)
    differs from how it is started now; with ``options_key`` the options are
    ``config[options_key]``, and ``fallback`` names the rest of the configuration when only that
    differs."""
    if saved == current:
        return
    a, b = (saved.get(options_key, {}), current.get(options_key, {})) if options_key else (saved, current)
    diff = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
    raise ValueError(f"--resume: the run in {str(out)!r} was started with different options"
                     f" ({', '.join(diff) or fallback}); use the same ones")


# --- errors a user causes --------------------------------------------------------------------

USER_ERRORS = (ValueError, KeyError, OSError)
"""What a command reports as one line and a non-zero exit instead of a traceback: a bad option,
name or value (``ValueError``, ``ScenarioError`` among them, and ``KeyError`` for an unknown
key), and a file that is missing, not ours or cannot be written (``OSError``: missing paths,
an ``--out`` that is a file, a full disk). Every other exception is a bug and keeps its
traceback."""


class CommandParser(argparse.ArgumentParser):
    """The commands' argument parser: an error is one line, ``prog: error: …``, and exit status
    2 — argparse's words without its usage block (``--help`` prints that)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {' '.join(str(message).split())}\n")


def fail(parser: argparse.ArgumentParser, exc: BaseException) -> NoReturn:
    """Report ``exc`` (one of :data:`USER_ERRORS`) as ``prog: error: …`` on one line and exit
    with status 2."""
    message = exc.args[0] if isinstance(exc, KeyError) and exc.args else str(exc)
    parser.exit(2, f"{parser.prog}: error: {' '.join(str(message).split())}\n")
