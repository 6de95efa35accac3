// The official Foxglove WebSocket client (@foxglove/ws-protocol) against `slopemap view --foxglove`.
// Usage: node client.js URL TOPIC... ; offers only the protocol's own subprotocol
// (FoxgloveClient.SUPPORTED_SUBPROTOCOL, "foxglove.websocket.v1"), subscribes to each TOPIC and
// prints one JSON line per event: {"open": protocol}, {"channel": advertised channel}, then the first
// message of each topic as {"topic", "data": base64 payload}; exits 0 once every topic has sent one,
// 1 on an error or after 30 s.
const { FoxgloveClient } = require("@foxglove/ws-protocol");
const WebSocket = require("ws");

const [url, ...topics] = process.argv.slice(2);
const ws = new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL]);
const client = new FoxgloveClient({ ws });
const topicBySubscription = new Map();
const pending = new Set(topics);
const say = (obj) => process.stdout.write(JSON.stringify(obj) + "\n");
// stdout to a pipe is written asynchronously: exit once what was said is out
const finish = (code) => process.stdout.write("", () => process.exit(code));
const timer = setTimeout(() => { say({ error: `timed out waiting for ${[...pending].join(", ")}` }); finish(1); }, 30000);

client.on("open", () => say({ open: ws.protocol }));
client.on("error", (err) => { say({ error: String(err && err.message || err) }); finish(1); });
client.on("close", () => { if (pending.size) { say({ error: "closed" }); finish(1); } });
client.on("advertise", (channels) => {
  for (const ch of channels) {
    if (!pending.has(ch.topic)) continue;
    say({ channel: ch });
    topicBySubscription.set(client.subscribe(ch.id), ch.topic);
  }
});
client.on("message", ({ subscriptionId, data }) => {
  const topic = topicBySubscription.get(subscriptionId);
  if (!pending.delete(topic)) return;
  say({ topic, data: Buffer.from(data.buffer, data.byteOffset, data.byteLength).toString("base64") });
  if (pending.size === 0) { clearTimeout(timer); client.close(); finish(0); }
});
