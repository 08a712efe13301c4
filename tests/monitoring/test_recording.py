"""shared.recording: MCAP layout, publish times, the queued writer, and reading damaged files."""

from __future__ import annotations

import threading
import time

import msgpack
import pytest
from mcap.reader import make_reader

from shared.recording import (
    MESSAGE_ENCODING,
    NotARecording,
    QueuedRecorder,
    RecordingDamaged,
    RecordingError,
    RecordingWriter,
    iter_messages,
    publish_time_ns,
    read_recording,
)


def payload(i: int, stamp: float | None = None) -> bytes:
    msg = {"seq": i, "value": [float(i)] * 8}
    if stamp is not None:
        msg["stamp"] = stamp
    return msgpack.packb(msg)


def write_sample_file(path, n: int = 600, keys: int = 3, chunk_size: int = 4096) -> list[tuple[str, bytes]]:
    written = []
    with RecordingWriter(path, {"robot": "mm1", "note": "unit test"}, chunk_size=chunk_size) as w:
        for i in range(n):
            key = f"mobman/mm1/k{i % keys}"
            data = payload(i, stamp=0.05 * i)
            w.write(key, data, log_time_ns=1_000_000_000 + i * 1000, publish_time_ns=publish_time_ns(data, None, 0))
            written.append((key, data))
    return written


def test_round_trip_keeps_payloads_times_and_metadata(tmp_path):
    path = tmp_path / "a.mcap"
    written = write_sample_file(path)
    contents = read_recording(path)
    assert contents.complete and contents.damage is None
    assert contents.metadata == {"robot": "mm1", "note": "unit test"}
    assert [(m.key, m.data) for m in contents.messages] == written
    assert contents.messages[10].log_time_ns == 1_000_000_000 + 10_000
    assert contents.messages[10].publish_time_ns == 500_000_000  # stamp 0.5 s
    # per-channel sequence numbers count from 0
    assert [m.sequence for m in contents.messages[:6]] == [0, 0, 0, 1, 1, 1]


def test_file_is_standard_mcap_one_channel_per_key(tmp_path):
    """The official indexed reader sees msgpack channels, one per key, with every message."""
    path = tmp_path / "a.mcap"
    write_sample_file(path, n=90, keys=3)
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        topics = sorted(ch.topic for ch in summary.channels.values())
        assert topics == ["mobman/mm1/k0", "mobman/mm1/k1", "mobman/mm1/k2"]
        assert {ch.message_encoding for ch in summary.channels.values()} == {MESSAGE_ENCODING}
        assert summary.statistics.message_count == 90
        assert sum(1 for _ in reader.iter_messages()) == 90


def test_publish_time_prefers_stamp_then_zenoh_then_log():
    assert publish_time_ns(payload(0, stamp=1.25), 7, 9) == 1_250_000_000
    assert publish_time_ns(payload(0), 7, 9) == 7
    assert publish_time_ns(payload(0), None, 9) == 9
    assert publish_time_ns(b"\xc1garbage", None, 9) == 9
    assert publish_time_ns(msgpack.packb({"stamp": float("nan")}), None, 9) == 9
    assert publish_time_ns(msgpack.packb({"stamp": True}), None, 9) == 9
    assert publish_time_ns(msgpack.packb({"stamp": -1.0}), 5, 9) == 5


@pytest.mark.parametrize("cut_fraction", [0.2, 0.5, 0.9])
def test_truncated_file_keeps_messages_before_the_damage(tmp_path, cut_fraction):
    path = tmp_path / "a.mcap"
    written = write_sample_file(path, n=1000)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * cut_fraction)])
    contents = read_recording(cut)
    assert not contents.complete
    assert isinstance(contents.damage, RecordingDamaged)
    n = len(contents.messages)
    assert contents.damage.messages_read == n
    assert "truncated" in str(contents.damage) or "past the end" in str(contents.damage)
    # Chunks are 4 KiB: at most one chunk's worth of messages is lost at the cut.
    assert n > 0
    assert len(written) * cut_fraction - n < 60
    assert [(m.key, m.data) for m in contents.messages] == written[:n]


def test_iter_messages_raises_after_yielding_good_ones(tmp_path):
    path = tmp_path / "a.mcap"
    write_sample_file(path, n=500)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    seen = []
    with pytest.raises(RecordingDamaged) as info:
        for msg in iter_messages(cut):
            seen.append(msg)
    assert info.value.messages_read == len(seen) > 0


def test_bit_flip_is_reported_as_corrupt(tmp_path):
    path = tmp_path / "a.mcap"
    written = write_sample_file(path, n=1000)
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    contents = read_recording(bad)
    assert contents.damage is not None and "corrupt" in str(contents.damage)
    assert [(m.key, m.data) for m in contents.messages] == written[: len(contents.messages)]


def test_not_a_recording(tmp_path):
    with pytest.raises(NotARecording, match="cannot open"):
        read_recording(tmp_path / "missing.mcap")
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    with pytest.raises(NotARecording, match="empty"):
        read_recording(empty)
    text = tmp_path / "text.mcap"
    text.write_bytes(b"hello, this is not mcap at all")
    with pytest.raises(NotARecording, match="bad magic"):
        read_recording(text)


def test_unclosed_writer_file_is_damaged_not_fatal(tmp_path):
    """A recorder killed before close leaves a file without footer: the flushed chunks are readable."""
    path = tmp_path / "killed.mcap"
    w = RecordingWriter(path, chunk_size=2048)
    for i in range(300):
        w.write("mobman/mm1/x", payload(i), log_time_ns=i)
    w.flush()
    snapshot = path.read_bytes()  # what a kill -9 would leave on disk
    w.close()
    killed = tmp_path / "snapshot.mcap"
    killed.write_bytes(snapshot)
    contents = read_recording(killed)
    assert contents.damage is not None and not contents.complete
    assert 0 < len(contents.messages) < 300


def test_writer_refuses_bad_path_and_write_after_close(tmp_path):
    with pytest.raises(RecordingError, match="cannot create"):
        RecordingWriter(tmp_path / "no" / "such" / "dir" / "x.mcap")
    w = RecordingWriter(tmp_path / "x.mcap")
    w.close()
    w.close()  # twice is fine
    with pytest.raises(RecordingError, match="after close"):
        w.write("k", b"\x80", 0)


def test_queued_recorder_from_many_threads_loses_nothing(tmp_path):
    path = tmp_path / "q.mcap"
    rec = QueuedRecorder(RecordingWriter(path))
    per_thread = 2000

    def produce(k: int) -> None:
        for i in range(per_thread):
            rec.enqueue(f"mobman/mm1/t{k}", payload(i, stamp=float(i)), time.time_ns(), None)

    threads = [threading.Thread(target=produce, args=(k,)) for k in range(4)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    stats = rec.close()
    assert stats.received == stats.written == 4 * per_thread and stats.dropped == 0
    contents = read_recording(path)
    assert contents.complete and len(contents.messages) == 4 * per_thread
    for k in range(4):
        seqs = [msgpack.unpackb(m.data)["seq"] for m in contents.messages if m.key == f"mobman/mm1/t{k}"]
        assert seqs == list(range(per_thread))  # per key, in order
    assert rec.enqueue("mobman/mm1/late", b"\x80", 0) is False  # closed: counted, not written
    assert rec.stats.dropped == 1


def test_queued_recorder_drops_and_counts_beyond_its_limit(tmp_path):
    rec = QueuedRecorder(RecordingWriter(tmp_path / "q.mcap"), queue_limit_bytes=10)
    accepted = [rec.enqueue("k", b"123456", 0) for _ in range(3)]
    stats = rec.close()
    # The writer thread may drain between enqueues, so at least the first fits and all are accounted for.
    assert accepted[0] is True
    assert stats.written + stats.dropped == 3
    assert stats.written == sum(accepted)
