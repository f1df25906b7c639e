"""Independent reader of fuzzyloop MCAP logs (the `mcap` package from PyPI), for tests/mcap_live.rs.

Usage: python3 read_mcap.py OUT FILE...  -> one JSON line per FILE into OUT:
{"file", "footer": bool (finished), "schemas": {name: {"encoding", "data"}}, "channels":
{id: {"topic", "encoding", "schema"}}, "messages": [[channel_id, sequence, log_time, data]],
"truncated": bool (the reader hit the end of the file before a footer), "whole_records": bool
(the file ends at a record boundary: nothing cut in half)}
Read record by record (StreamReader), so a file without summary (a logger that hit a full disk
or was killed) is read as far as it is whole.
"""
import json
import struct
import sys

from mcap.exceptions import EndOfFile
from mcap.records import Channel, Chunk, Footer, Message, Schema
from mcap.stream_reader import StreamReader

sink = open(sys.argv[1], "w")
for path in sys.argv[2:]:
    out = {"file": path, "footer": False, "schemas": {}, "channels": {}, "messages": [], "truncated": False}
    schemas = {}
    with open(path, "rb") as f:
        try:
            for r in StreamReader(f, emit_chunks=False).records:
                if isinstance(r, Schema):
                    schemas[r.id] = r.name
                    out["schemas"][r.name] = {"encoding": r.encoding, "data": r.data.decode()}
                elif isinstance(r, Channel):
                    out["channels"][r.id] = {
                        "topic": r.topic,
                        "encoding": r.message_encoding,
                        "schema": schemas.get(r.schema_id),
                    }
                elif isinstance(r, Message):
                    out["messages"].append([r.channel_id, r.sequence, r.log_time, json.loads(r.data)])
                elif isinstance(r, Footer):
                    out["footer"] = True
        except EndOfFile:
            out["truncated"] = True
    with open(path, "rb") as f:
        data = f.read()
    off = 8  # after the leading magic: opcode (1 byte) + length (u64 LE) + body, repeated
    while off + 9 <= len(data) and data[off : off + 8] != b"\x89MCAP0\r\n":
        off += 9 + struct.unpack_from("<Q", data, off + 1)[0]
    if data[off : off + 8] == b"\x89MCAP0\r\n":
        off += 8
    out["whole_records"] = off == len(data)
    sink.write(json.dumps(out) + "\n")
sink.close()
