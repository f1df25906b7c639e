#!/usr/bin/env python3
"""Two Foxglove clients of `fuzzyloop live`, as tests/live_drops.rs: a reader that reads every
message and a stalled client (SO_RCVBUF 4096 before connect) that subscribes and never reads
again. Raw sockets, so that nothing reads the stalled client's socket behind its back.
Usage: clients.py PORT SECONDS"""
import base64, json, os, socket, struct, sys, time

def recv_exact(s, n):
    b = b""
    while len(b) < n:
        c = s.recv(n - len(b))
        if not c:
            raise EOFError
        b += c
    return b

def read_frame(s):
    h = recv_exact(s, 2)
    op, ln = h[0] & 0x0F, h[1] & 0x7F
    if ln == 126:
        ln = struct.unpack(">H", recv_exact(s, 2))[0]
    elif ln == 127:
        ln = struct.unpack(">Q", recv_exact(s, 8))[0]
    return op, recv_exact(s, ln)

def send_text(s, text):
    data = text.encode()
    mask = os.urandom(4)
    hdr = bytes([0x81])
    n = len(data)
    if n < 126:
        hdr += bytes([0x80 | n])
    elif n < 65536:
        hdr += bytes([0x80 | 126]) + struct.pack(">H", n)
    else:
        hdr += bytes([0x80 | 127]) + struct.pack(">Q", n)
    s.sendall(hdr + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(data)))

def connect(port, rcvbuf=None):
    deadline = time.time() + 30
    while True:
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        if rcvbuf:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
        try:
            s.connect(("127.0.0.1", port))
            break
        except OSError:
            s.close()
            if time.time() > deadline:
                raise
            time.sleep(0.05)
    key = base64.b64encode(os.urandom(16)).decode()
    s.sendall((f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n"
               f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
               f"Sec-WebSocket-Protocol: foxglove.websocket.v1\r\n\r\n").encode())
    resp = b""
    while b"\r\n\r\n" not in resp:
        resp += s.recv(1)
    assert b" 101 " in resp.split(b"\r\n")[0], resp
    while True:
        op, payload = read_frame(s)
        if op == 1:
            v = json.loads(payload)
            if v.get("op") == "advertise":
                subs = [{"id": 100 + c["id"], "channelId": c["id"]} for c in v["channels"]]
                send_text(s, json.dumps({"op": "subscribe", "subscriptions": subs}))
                return s

port, secs = int(sys.argv[1]), float(sys.argv[2])
fast = connect(port)
stalled = connect(port, 4096)
fast.settimeout(0.2)
n = 0
end = time.time() + secs
while time.time() < end:
    try:
        read_frame(fast)
        n += 1
    except socket.timeout:
        pass
print(f"reader got {n} messages", flush=True)
