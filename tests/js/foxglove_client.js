// Foxglove's own client library (@foxglove/ws-protocol's FoxgloveClient, over the `ws` package:
// node 20 has no global WebSocket) against `fuzzyloop live`, for tests/mcap_live.rs: connects
// with the client's subprotocol, takes serverInfo and the advertised channels, subscribes to
// every channel and collects messageData until WANT states and commands and one status
// arrived (or TIMEOUT_S passed). It also reads the server's parameters and tries to set one
// (the live view's are read-only). Writes one JSON object to OUT.
//
// Usage: node foxglove_client.js OUT ws://127.0.0.1:PORT WANT TIMEOUT_S
"use strict";
const fs = require("fs");
const { FoxgloveClient } = require("@foxglove/ws-protocol");
const { WebSocket } = require("ws");

const [out, url, wantArg, timeoutArg] = process.argv.slice(2);
const want = Number(wantArg);
const deadline = Date.now() + Number(timeoutArg) * 1000;
const decoder = new TextDecoder();

function finish(result, code) {
  fs.writeFileSync(out, JSON.stringify(result));
  process.exit(code);
}

let result = null;
// Whatever arrived by the deadline is written; the test judges it.
setTimeout(() => finish(result, 0), Number(timeoutArg) * 1000);

function attempt() {
  const ws = new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL]);
  const client = new FoxgloveClient({ ws });
  result = {
    subprotocol: null,
    serverInfo: null,
    channels: [],
    parameters: null,
    afterSet: null,
    statuses: [],
    got: { state: [], command: [], status: [] },
  };
  const topicOf = new Map(); // subscription id -> "state" | "command" | "status"
  let opened = false;
  client.on("open", () => {
    opened = true;
    result.subprotocol = ws.protocol;
  });
  client.on("serverInfo", (info) => {
    result.serverInfo = info;
    if (info.capabilities.includes("parameters")) {
      client.getParameters([], "all");
    }
  });
  client.on("parameterValues", ({ parameters, id }) => {
    if (id === "all") {
      result.parameters = parameters;
      client.setParameters([{ name: "timing.period", value: 0.5 }], "set");
    } else if (id === "set") {
      result.afterSet = parameters;
    }
  });
  client.on("status", (s) => {
    result.statuses.push(s);
  });
  client.on("advertise", (channels) => {
    for (const c of channels) {
      result.channels.push(c);
      topicOf.set(client.subscribe(c.id), c.topic.split("/").pop());
    }
  });
  client.on("message", ({ subscriptionId, timestamp, data }) => {
    const what = topicOf.get(subscriptionId);
    const list = result.got[what];
    if (list === undefined) return;
    list.push({ sub: subscriptionId, time: timestamp.toString(), payload: JSON.parse(decoder.decode(data)) });
    const g = result.got;
    if (g.state.length >= want && g.command.length >= want && g.status.length > 0 && result.afterSet) {
      client.close();
      finish(result, 0);
    }
  });
  client.on("error", (e) => {
    // The server may still be starting: retry until the deadline.
    if (!opened && Date.now() < deadline) {
      setTimeout(attempt, 100);
    } else {
      result.error = String(e && e.message ? e.message : e);
      finish(result, 1);
    }
  });
}

attempt();
