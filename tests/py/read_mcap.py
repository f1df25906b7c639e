"""Independent reader of fuzzyloop MCAP logs (the `mcap` package from PyPI), for tests/mcap_live.rs.

Usage: python3 read_mcap.py OUT FILE...  -> one JSON line per FILE into OUT:
{"file", "footer": bool (finished), "schemas": {name: {"encoding", "data"}}, "channels":
{id: {"topic", "encoding", "schema"}}, "messages": [[channel_id, sequence, log_time, data]],
"truncated": bool (the reader hit the end of the file inside a record)}
Read record by record (StreamReader), so a file without summary (a logger that hit a full disk
or was killed) is read as far as it is whole.
"""
import json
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
    sink.write(json.dumps(out) + "\n")
sink.close()
