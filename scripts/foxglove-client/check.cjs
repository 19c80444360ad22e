// Connects Foxglove's reference client (@foxglove/ws-protocol) to a launchbench live view,
// subscribes to every channel as it is advertised, checks each message against its channel's
// JSON schema (fields) and prints one JSON summary on stdout when the server closes.
// Usage: node check.cjs ws://HOST:PORT
"use strict";
const { FoxgloveClient } = require("@foxglove/ws-protocol");
const { WebSocket } = require("ws");

const url = process.argv[2];
if (!url) {
  console.error("usage: node check.cjs ws://HOST:PORT");
  process.exit(2);
}
const ws = new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL]);
const client = new FoxgloveClient({ ws });
const subs = new Map();
const counts = {};
const problems = [];
const statuses = [];
let serverInfo = null;
let advertised = 0;
const decoder = new TextDecoder();

client.on("serverInfo", (info) => (serverInfo = info));
client.on("status", (s) => statuses.push(s.message));
client.on("advertise", (channels) => {
  for (const c of channels) {
    advertised += 1;
    let props = [];
    try {
      props = Object.keys(JSON.parse(c.schema).properties ?? {});
    } catch (e) {
      problems.push(`${c.topic}: schema is not JSON: ${e}`);
    }
    if (c.encoding !== "json" || c.schemaEncoding !== "jsonschema") {
      problems.push(`${c.topic}: encoding ${c.encoding}/${c.schemaEncoding}`);
    }
    subs.set(client.subscribe(c.id), { topic: c.topic, props });
  }
});
client.on("message", ({ subscriptionId, data }) => {
  const s = subs.get(subscriptionId);
  if (!s) {
    problems.push(`data on unknown subscription ${subscriptionId}`);
    return;
  }
  let m;
  try {
    m = JSON.parse(decoder.decode(data));
  } catch (e) {
    problems.push(`${s.topic}: payload is not JSON: ${e}`);
    return;
  }
  if (s.props.length > 0) {
    for (const k of Object.keys(m)) {
      if (!s.props.includes(k)) problems.push(`${s.topic}: field ${k} is not in its schema`);
    }
  }
  counts[s.topic] = (counts[s.topic] ?? 0) + 1;
});
client.on("error", (e) => problems.push(`client error: ${e}`));
client.on("close", () => {
  const out = {
    subprotocol: ws.protocol,
    serverInfo,
    advertised,
    counts,
    problems: problems.slice(0, 20),
    problemCount: problems.length,
    statuses,
  };
  process.stdout.write(JSON.stringify(out) + "\n");
  process.exit(0);
});
