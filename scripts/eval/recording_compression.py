"""Chunk compression of a recording, compared: the messages of a recording written again with
the PyPI ``mcap`` writer in chunks of the recorder's size, uncompressed, LZ4 and zstd (level 3,
the recorder's), printing each file's size and the time to write and to read it back.

    python scripts/eval/recording_compression.py FILE.mcap
"""

from __future__ import annotations

import io
import sys
import time

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer


def rewrite(messages: list, schemas: dict, channels: dict, compression: CompressionType, chunk_size: int) -> tuple[bytes, float]:
    out = io.BytesIO()
    t = time.perf_counter()
    w = Writer(out, chunk_size=chunk_size, compression=compression)
    w.start(profile="", library="recording_compression")
    sid = {k: w.register_schema(s.name, s.encoding, s.data) for k, s in schemas.items()}
    cid = {k: w.register_channel(c.topic, c.message_encoding, sid[c.schema_id], c.metadata) for k, c in channels.items()}
    for ch, log_time, data in messages:
        w.add_message(cid[ch], log_time, data, log_time)
    w.finish()
    return out.getvalue(), time.perf_counter() - t


def main() -> None:
    path = sys.argv[1]
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        messages = [(c.id, m.log_time, m.data) for _, c, m in reader.iter_messages()]
        chunks = summary.chunk_indexes
        chunk_size = int(sum(c.uncompressed_size for c in chunks) / max(len(chunks), 1))
    raw = sum(len(d) for _, _, d in messages)
    print(f"{path}: {len(messages)} messages, {raw / 1e6:.2f} MB of message data, chunks of {chunk_size / 1e3:.0f} kB on average")
    for name, c in [("none", CompressionType.NONE), ("lz4", CompressionType.LZ4), ("zstd", CompressionType.ZSTD)]:
        data, t_write = rewrite(messages, summary.schemas, summary.channels, c, chunk_size)
        t = time.perf_counter()
        n = sum(1 for _ in make_reader(io.BytesIO(data)).iter_messages())
        t_read = time.perf_counter() - t
        assert n == len(messages)
        print(f"  {name:5s} {len(data) / 1e6:7.2f} MB ({len(data) / raw:.2f} of the data), write {t_write:.2f} s, read {t_read:.2f} s")


if __name__ == "__main__":
    main()
