"""MCAP recordings of the key space: writing, a queued writer thread, and damage-tolerant reading.

Layout of a mobman recording (readable by any MCAP tool, e.g. Foxglove):

* one channel per Zenoh key (topic = the full key, ``mobman/mm1/sensor/odom``),
  ``message_encoding = "msgpack"``, no schema (payloads are self-describing maps);
* every message carries the exact payload bytes as published, ``log_time`` =
  wall time of receipt [ns since the Unix epoch], ``publish_time`` = the
  message's own ``stamp`` (s → ns) when it has a finite, non-negative one, else
  the Zenoh timestamp, else the log time;
* beside them, optionally, Foxglove channels (topics ``/scan``, ``/tf``, …) with their
  schemas in the file (protobuf for Foxglove's built-in schemas, JSON schema for the
  weights), written by ``mobman record`` through shared/foxglove_convert.py;
  ``iter_messages`` yields only the msgpack channels unless asked for more;
* chunks of ``CHUNK_SIZE`` bytes, uncompressed (no zstd/lz4 dependency), with
  CRCs, so a file cut short (a killed recorder, a full disk) loses at most the
  chunk being written, and everything before it stays readable.

Reading is record by record through ``mcap.stream_reader.StreamReader``; the
first damaged record stops the read with ``RecordingDamaged``, after every good
message before it has been yielded.
"""

from __future__ import annotations

import math
import os
import queue
import struct
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, NamedTuple

import msgpack
from mcap.exceptions import EndOfFile, McapError, RecordLengthLimitExceeded
from mcap.records import Channel, Footer, Message, Metadata
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from shared.exceptions import MobmanError

MESSAGE_ENCODING = "msgpack"
PROFILE = "mobman"
CHUNK_SIZE = 512 * 1024  # B: the most a crash can lose; small enough, large enough for index efficiency
QUEUE_LIMIT_BYTES = 512 * 1024 * 1024  # queued payloads beyond this are dropped and counted


class RecordingError(MobmanError):
    """A recording cannot be written or read."""


class NotARecording(RecordingError):
    """The file is missing, empty or not MCAP at all."""


class RecordingDamaged(RecordingError):
    """The recording is damaged (truncated or corrupt) after ``messages_read`` good messages."""

    def __init__(self, path: str | Path, messages_read: int, detail: str):
        super().__init__(f"{path}: damaged after {messages_read} messages: {detail}")
        self.path = str(path)
        self.messages_read = messages_read
        self.detail = detail


class RecordedMessage(NamedTuple):
    """One recorded sample: full key, exact payload bytes, times in ns since the epoch."""

    key: str
    data: bytes
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    message_encoding: str = MESSAGE_ENCODING  # the channel's; "msgpack" for mobman keys


def publish_time_ns(data: bytes, zenoh_time_ns: int | None, log_time_ns: int) -> int:
    """The publish time of a payload: its ``stamp`` [s] if usable, else the Zenoh time, else the log time [ns]."""
    try:
        msg = msgpack.unpackb(data, raw=False)
    except Exception:  # not msgpack at all: msgpack raises several unrelated types
        msg = None
    stamp = msg.get("stamp") if isinstance(msg, dict) else None
    if isinstance(stamp, (int, float)) and not isinstance(stamp, bool) and math.isfinite(stamp) and 0 <= stamp < 2**33:
        return int(round(stamp * 1e9))
    if zenoh_time_ns is not None:
        return int(zenoh_time_ns)
    return int(log_time_ns)


class RecordingWriter:
    """Writes a mobman MCAP recording; one channel per key, registered on first use.

    Not thread-safe: use it from one thread (``QueuedRecorder`` does).
    """

    def __init__(self, path: str | Path, metadata: dict[str, str] | None = None, chunk_size: int = CHUNK_SIZE):
        self.path = Path(path)
        try:
            self._file: IO[bytes] = open(self.path, "wb")
        except OSError as exc:
            raise RecordingError(f"{self.path}: cannot create the recording: {exc.strerror}") from exc
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=CompressionType.NONE)
        self._writer.start(profile=PROFILE, library="mobman")
        if metadata:
            self._writer.add_metadata("mobman", {str(k): str(v) for k, v in metadata.items()})
        self._channels: dict[str, int] = {}
        self._schema_channels: dict[str, int] = {}  # Foxglove topics (write_with_schema)
        self._sequence: dict[int, int] = {}
        self.messages_written = 0
        self.bytes_written = 0
        self.schema_messages_written = 0
        self.schema_bytes_written = 0
        self._closed = False

    def write(self, key: str, data: bytes, log_time_ns: int, publish_time_ns: int | None = None) -> None:
        """Append one message on ``key`` (exact payload ``data``); ``publish_time_ns`` defaults to the log time."""
        if self._closed:
            raise RecordingError(f"{self.path}: write after close")
        channel_id = self._channels.get(key)
        if channel_id is None:
            channel_id = self._writer.register_channel(topic=key, message_encoding=MESSAGE_ENCODING, schema_id=0)
            self._channels[key] = channel_id
            self._sequence[channel_id] = 0
        seq = self._sequence[channel_id]
        self._sequence[channel_id] = seq + 1
        self._writer.add_message(
            channel_id=channel_id,
            log_time=int(log_time_ns),
            publish_time=int(log_time_ns if publish_time_ns is None else publish_time_ns),
            data=data,
            sequence=seq,
        )
        self.messages_written += 1
        self.bytes_written += len(data)

    def write_with_schema(self, topic: str, schema_name: str, schema_encoding: str, schema_data: bytes,
                          message_encoding: str, data: bytes, log_time_ns: int, publish_time_ns: int) -> None:
        """Append one message on a channel with a schema (a Foxglove channel); schema and channel on first use."""
        if self._closed:
            raise RecordingError(f"{self.path}: write after close")
        channel_id = self._schema_channels.get(topic)
        if channel_id is None:
            schema_id = self._writer.register_schema(name=schema_name, encoding=schema_encoding, data=schema_data)
            channel_id = self._writer.register_channel(topic=topic, message_encoding=message_encoding, schema_id=schema_id)
            self._schema_channels[topic] = channel_id
            self._sequence[channel_id] = 0
        seq = self._sequence[channel_id]
        self._sequence[channel_id] = seq + 1
        self._writer.add_message(channel_id=channel_id, log_time=int(log_time_ns), publish_time=int(publish_time_ns),
                                 data=data, sequence=seq)
        self.schema_messages_written += 1
        self.schema_bytes_written += len(data)

    @property
    def keys(self) -> list[str]:
        """Keys that have a (msgpack) channel so far, in order of first appearance."""
        return list(self._channels)

    def flush(self) -> None:
        """Push finished chunks to the OS so a crash keeps them."""
        if not self._closed:
            self._file.flush()

    def close(self) -> None:
        """Write the summary and footer and close the file. Safe to call twice."""
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.finish()
        finally:
            self._file.close()

    def __enter__(self) -> "RecordingWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@dataclass
class RecorderStats:
    """What a QueuedRecorder did: messages/bytes received, written, dropped (queue over its limit)."""

    received: int = 0
    written: int = 0
    dropped: int = 0
    bytes_received: int = 0
    queue_high_water_bytes: int = 0
    errors: list[str] = field(default_factory=list)


class QueuedRecorder:
    """A RecordingWriter fed through a queue by any thread; a writer thread does the file I/O.

    ``enqueue`` is what a Zenoh subscriber callback calls: it only appends to a
    queue, so the callback never blocks on the disk. Payloads beyond
    ``queue_limit_bytes`` waiting in the queue are dropped and counted (the
    recorder never grows without bound).
    """

    _STOP = object()

    def __init__(self, writer: RecordingWriter, queue_limit_bytes: int = QUEUE_LIMIT_BYTES, flush_every_s: float = 0.5,
                 after_write: Callable[[str, bytes, int, int], None] | None = None):
        self.writer = writer
        # Called on the writer thread after each message is written (key, data, log ns, publish ns):
        # mobman record adds the Foxglove channels there, off the Zenoh callback.
        self._after_write = after_write
        self.stats = RecorderStats()
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._queued_bytes = 0
        self._lock = threading.Lock()
        self._limit = queue_limit_bytes
        self._flush_every_s = flush_every_s
        self._thread = threading.Thread(target=self._run, name="mcap-writer", daemon=True)
        self._thread.start()
        self._closed = False

    def enqueue(self, key: str, data: bytes, log_time_ns: int, zenoh_time_ns: int | None = None) -> bool:
        """Queue one sample; returns False (and counts a drop) when the queue is full or closed."""
        with self._lock:
            self.stats.received += 1
            self.stats.bytes_received += len(data)
            if self._closed or self._queued_bytes + len(data) > self._limit:
                self.stats.dropped += 1
                return False
            self._queued_bytes += len(data)
            self.stats.queue_high_water_bytes = max(self.stats.queue_high_water_bytes, self._queued_bytes)
        self._queue.put((key, data, log_time_ns, zenoh_time_ns))
        return True

    def drop(self, reason: str) -> None:
        """Count a sample lost before it reached the queue (e.g. a failing callback)."""
        with self._lock:
            self.stats.received += 1
            self.stats.dropped += 1
            if len(self.stats.errors) < 10:
                self.stats.errors.append(reason)

    def _run(self) -> None:
        while True:
            try:
                item = self._queue.get(timeout=self._flush_every_s)
            except queue.Empty:
                self.writer.flush()
                continue
            if item is self._STOP:
                return
            key, data, log_time_ns, zenoh_time_ns = item
            with self._lock:
                self._queued_bytes -= len(data)
            try:
                publish_ns = publish_time_ns(data, zenoh_time_ns, log_time_ns)
                self.writer.write(key, data, log_time_ns, publish_ns)
                self.stats.written += 1
                if self._after_write is not None:
                    self._after_write(key, data, log_time_ns, publish_ns)
            except (RecordingError, OSError) as exc:
                # Disk full or the like: keep counting, keep draining, report at close.
                self.stats.dropped += 1
                if len(self.stats.errors) < 10:
                    self.stats.errors.append(str(exc))

    def close(self) -> RecorderStats:
        """Stop accepting, write everything queued, finish the file. Safe to call twice."""
        with self._lock:
            if self._closed:
                return self.stats
            self._closed = True
        self._queue.put(self._STOP)
        self._thread.join()
        self.writer.close()
        return self.stats

    def __enter__(self) -> "QueuedRecorder":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class _ExactReader:
    """File wrapper whose short reads raise EOFError, so a cut-off record is never taken as whole.

    (The mcap stream reader accepts a short read silently as the record's data.)
    """

    def __init__(self, fh: IO[bytes]):
        self._fh = fh

    def read(self, n: int = -1) -> bytes:
        data = self._fh.read(n)
        if n is not None and n > 0 and len(data) != n:
            raise EOFError(f"file ends {n - len(data)} bytes into a record")
        return data


# What the mcap reader raises on damaged bytes: its own errors, and plain
# struct/unicode/value errors from parsing garbage.
_DAMAGE = (McapError, EOFError, struct.error, ValueError, OverflowError, MemoryError)


@dataclass
class RecordingContents:
    """Everything readable from a recording: messages in file order, metadata, and the damage if any."""

    messages: list[RecordedMessage]
    metadata: dict[str, str]
    damage: RecordingDamaged | None
    complete: bool  # the footer was reached: the recorder closed the file properly


def iter_messages(path: str | Path, metadata_out: dict | None = None,
                  encodings: tuple[str, ...] | None = (MESSAGE_ENCODING,)) -> Iterator[RecordedMessage]:
    """Yield every message of a recording in file order.

    ``metadata_out``, if given, receives the recording's metadata records. ``encodings``: the
    channels' message encodings to yield (default msgpack only: the mobman keys, not the
    Foxglove channels beside them); None yields every channel. ``messages_read`` of a
    damage counts the yielded messages.

    Raises:
        NotARecording: the file does not exist, is empty or does not start with the MCAP magic.
        RecordingDamaged: after the last good message, when the file is truncated
            (including a recorder killed before it wrote the footer) or corrupt.
    """
    path = Path(path)
    try:
        fh = open(path, "rb")
    except OSError as exc:
        raise NotARecording(f"{path}: cannot open: {exc.strerror}") from exc
    with fh:
        size = os.fstat(fh.fileno()).st_size
        if size == 0:
            raise NotARecording(f"{path}: empty file, not an MCAP recording")
        if fh.read(8) != b"\x89MCAP0\r\n":
            raise NotARecording(f"{path}: not an MCAP file (bad magic)")
        fh.seek(0)
        # record_size_limit = the file size: a corrupt length can never make the reader allocate more.
        reader = StreamReader(_ExactReader(fh), validate_crcs=True, record_size_limit=size)  # type: ignore[arg-type]  # a reader with read()
        channels: dict[int, tuple[str, str]] = {}
        count = 0
        records = reader.records
        while True:
            try:
                record = next(records)
            except StopIteration:
                return
            except _DAMAGE as exc:
                if isinstance(exc, RecordLengthLimitExceeded):
                    detail = f"a record runs past the end of the file ({exc}): truncated or corrupt length"
                elif isinstance(exc, (EOFError, EndOfFile)):
                    detail = "truncated: the file ends inside a record or before the footer (recorder not closed?)"
                else:
                    detail = f"corrupt: {type(exc).__name__}: {exc}"
                raise RecordingDamaged(path, count, detail) from exc
            if isinstance(record, Channel):
                channels[record.id] = (record.topic, record.message_encoding)
            elif isinstance(record, Message):
                channel = channels.get(record.channel_id)
                if channel is None:
                    raise RecordingDamaged(path, count, f"message on unknown channel {record.channel_id}")
                topic, encoding = channel
                if encodings is not None and encoding not in encodings:
                    continue
                count += 1
                yield RecordedMessage(topic, bytes(record.data), record.log_time, record.publish_time, record.sequence, encoding)
            elif isinstance(record, Metadata) and metadata_out is not None:
                metadata_out.update(record.metadata)
            elif isinstance(record, Footer):
                return


def read_recording(path: str | Path, encodings: tuple[str, ...] | None = (MESSAGE_ENCODING,)) -> RecordingContents:
    """Read a whole recording, keeping everything before any damage (``encodings`` as ``iter_messages``).

    Raises:
        NotARecording: as ``iter_messages``. Damage is returned, not raised.
    """
    metadata: dict[str, str] = {}
    messages: list[RecordedMessage] = []
    try:
        for msg in iter_messages(path, metadata, encodings):
            messages.append(msg)
    except RecordingDamaged as damage:
        return RecordingContents(messages, metadata, damage, complete=False)
    return RecordingContents(messages, metadata, None, complete=True)
