"""The Foxglove channels of a recording: each recorded mobman message also written in Foxglove's schemas.

``FoxgloveTap`` is the ``after_write`` hook of ``QueuedRecorder``: on the writer thread,
after a msgpack message of ``mobman/<robot>/…`` is written, it decodes it, converts it
(shared/foxglove_convert.py, as the live view does) and writes the results on Foxglove
topics (``/scan``, ``/tf``, …) with their schemas, at the same log and publish times.
A message that cannot be decoded or converted is counted and skipped: the msgpack
channel, the recording's ground truth, is never affected.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import msgpack

from shared import foxglove_convert as fc
from shared.recording import RecordingWriter
from shared.scenario import Scenario


@dataclass
class TapStats:
    converted: int = 0  # mobman messages converted
    written: int = 0  # Foxglove messages written
    errors: int = 0  # mobman messages that could not be decoded or converted
    last_errors: list[str] = field(default_factory=list)


class FoxgloveTap:
    """Writes the Foxglove form of each recorded message of one robot into the same recording."""

    def __init__(self, writer: RecordingWriter, robot: str, scenario: Scenario | None):
        self.writer = writer
        self.prefix = f"mobman/{robot}/"
        self.converter = fc.Converter(scenario)
        self.stats = TapStats()
        self._schemas = {t: fc.channel_schema(t) for t in fc.TOPICS}
        self._world_written = False
        self._keys = frozenset(fc.INPUT_KEYS)

    def _write(self, outs: list[fc.Out], log_ns: int, pub_ns: int) -> None:
        for out in outs:
            s = self._schemas[out.topic]
            self.writer.write_with_schema(out.topic, s.name, s.encoding, s.data, s.message_encoding, fc.encode(out), log_ns, pub_ns)
            self.stats.written += 1

    def __call__(self, key: str, data: bytes, log_time_ns: int, publish_time_ns: int) -> None:
        if not key.startswith(self.prefix) or key[len(self.prefix):] not in self._keys:
            return
        suffix = key[len(self.prefix):]
        try:
            if not self._world_written:
                # The world and the objects at their start, once before anything else of the robot.
                self._world_written = True
                self._write(self.converter.world(publish_time_ns / 1e9), log_time_ns, publish_time_ns)
            self._write(self.converter.convert(suffix, msgpack.unpackb(data, raw=False)), log_time_ns, publish_time_ns)
            self.stats.converted += 1
        except Exception as exc:  # noqa: BLE001 -- msgpack's, the converter's or the disk's errors: count, never stop recording
            self.stats.errors += 1
            if len(self.stats.last_errors) < 10:
                self.stats.last_errors.append(f"{suffix}: {type(exc).__name__}: {exc}")
