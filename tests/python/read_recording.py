"""Reads a Telehaptic station recording (MCAP) with the `mcap` package and prints one JSON line.

Usage: python3 read_recording.py FILE.mcap

A finished file is read through its summary (`make_reader`); a file a killed station left
without summary or footer is read as a stream (`NonSeekingReader`) up to its last complete
record, which is what the station's periodic flush guarantees (in file order: sorting by log
time would read to the end first and lose everything to the truncated tail). Prints
{"finished", "periods", "first_period", "last_period", "contiguous", "first_time_ns",
 "last_time_ns", "events", "channels", "schema_encoding", "metadata"}.
"""
import json
import sys

from mcap.exceptions import EndOfFile, McapError, RecordLengthLimitExceeded
from mcap.reader import NonSeekingReader, make_reader


def main() -> int:
    path = sys.argv[1]
    periods = []
    events = 0
    channels = set()
    schema_encoding = None
    metadata = {}
    finished = True
    try:
        with open(path, "rb") as f:
            reader = make_reader(f)
            reader.get_summary()
    except McapError:
        finished = False
    with open(path, "rb") as f:
        reader = make_reader(f) if finished else NonSeekingReader(f)
        try:
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                channels.add(channel.topic)
                schema_encoding = schema.encoding
                body = json.loads(message.data)
                if channel.topic == "/state":
                    periods.append((body["period"], message.log_time))
                elif channel.topic == "/events":
                    events += 1
        except (EndOfFile, RecordLengthLimitExceeded):
            # The end of an unfinished file: either cut mid-record, or the chunk being written
            # when the station died (its length is still the writer's 2^64-1 placeholder).
            if finished:
                raise
    with open(path, "rb") as f:
        reader = make_reader(f) if finished else NonSeekingReader(f)
        try:
            for m in reader.iter_metadata():
                metadata[m.name] = sorted(m.metadata.keys())
        except (EndOfFile, RecordLengthLimitExceeded):
            pass
    numbers = [p for p, _ in periods]
    print(json.dumps({
        "finished": finished,
        "periods": len(periods),
        "first_period": numbers[0] if numbers else None,
        "last_period": numbers[-1] if numbers else None,
        "contiguous": numbers == list(range(numbers[0], numbers[0] + len(numbers))) if numbers else False,
        "first_time_ns": periods[0][1] if periods else None,
        "last_time_ns": periods[-1][1] if periods else None,
        "events": events,
        "channels": sorted(channels),
        "schema_encoding": schema_encoding,
        "metadata": metadata,
    }))
    return 0


if __name__ == "__main__":
    sys.exit(main())
