"""A Foxglove WebSocket protocol v1 client (the `websockets` package from PyPI), for
tests/mcap_live.rs: connects with subprotocol foxglove.websocket.v1, reads serverInfo and
advertise, subscribes to every channel and collects messageData until WANT states and
commands and one status arrived. Writes one JSON object to OUT.

Usage: python3 foxglove_client.py OUT ws://127.0.0.1:PORT WANT TIMEOUT_S
"""
import asyncio
import json
import struct
import sys
import time

import websockets


async def main(out, url, want, timeout):
    deadline = time.monotonic() + timeout
    # The server may still be starting: retry the connection until the deadline.
    while True:
        try:
            ws = await websockets.connect(url, subprotocols=["foxglove.websocket.v1"], max_size=None)
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.1)
    async with ws:
        first = [json.loads(await ws.recv()), json.loads(await ws.recv())]
        adv = next(m for m in first if m["op"] == "advertise")
        subs = [{"id": 100 + c["id"], "channelId": c["id"]} for c in adv["channels"]]
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
        by_sub = {s["id"]: s["channelId"] for s in subs}
        topic = {c["id"]: c["topic"].rsplit("/", 1)[1] for c in adv["channels"]}
        got = {"state": [], "command": [], "status": []}
        while len(got["state"]) < want or len(got["command"]) < want or not got["status"]:
            left = deadline - time.monotonic()
            if left <= 0:
                break
            m = await asyncio.wait_for(ws.recv(), left)
            if isinstance(m, str):
                continue
            op, sub, t = struct.unpack_from("<BIQ", m)
            got[topic[by_sub[sub]]].append({"op": op, "sub": sub, "time": t, "payload": json.loads(m[13:])})
        with open(out, "w") as f:
            json.dump({"subprotocol": ws.subprotocol, "hello": first, "got": got}, f)


asyncio.run(main(sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4])))
