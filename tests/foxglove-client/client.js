// Foxglove's own client library (@foxglove/ws-protocol) against `decswarm run --foxglove`.
//
//   node client.js URL SUBPROTOCOL STATES
//
// Connects offering SUBPROTOCOL, checks that the server answers with it, subscribes to
// every /uav/N/state channel and prints, as one JSON line each, the channels advertised
// and then every UAV state received, until each UAV channel has given STATES messages.
// Exits 1 with a reason on stderr on any error, or after 60 s.
"use strict";
const { FoxgloveClient } = require("@foxglove/ws-protocol");
const WebSocket = require("ws");

const [url, subprotocol, wanted] = process.argv.slice(2);
const need = Number(wanted);
const fail = (why) => {
  process.stderr.write(`${subprotocol}: ${why}\n`);
  process.exit(1);
};
setTimeout(() => fail("fewer states than asked within 60 s"), 60_000).unref();

const ws = new WebSocket(url, [subprotocol]);
const client = new FoxgloveClient({ ws });
const topics = new Map(); // subscription id -> topic
const counts = new Map(); // topic -> states received
const decoder = new TextDecoder();

client.on("error", (e) => fail(`error: ${e && e.message ? e.message : e}`));
client.on("close", () => fail("the server closed the connection"));
client.on("open", () => {
  if (ws.protocol !== subprotocol) fail(`the server answered ${JSON.stringify(ws.protocol)}`);
});
client.on("serverInfo", (info) => console.log(JSON.stringify({ serverInfo: info.name })));
client.on("advertise", (channels) => {
  for (const ch of channels) {
    console.log(JSON.stringify({ channel: { topic: ch.topic, schemaName: ch.schemaName, encoding: ch.encoding } }));
    if (/^\/uav\/\d+\/state$/.test(ch.topic) && !counts.has(ch.topic)) {
      topics.set(client.subscribe(ch.id), ch.topic);
      counts.set(ch.topic, 0);
    }
  }
});
client.on("message", ({ subscriptionId, timestamp, data }) => {
  const topic = topics.get(subscriptionId);
  if (topic === undefined) fail(`a message for subscription ${subscriptionId}, which was never made`);
  const state = JSON.parse(decoder.decode(data));
  console.log(JSON.stringify({ topic, logTime: timestamp.toString(), state }));
  counts.set(topic, counts.get(topic) + 1);
  if ([...counts.values()].every((n) => n >= need)) {
    client.close();
    process.exit(0);
  }
});
