// A live-view client the project did not write: the official @foxglove/ws-protocol client (0.8.0,
// subprotocol foxglove.websocket.v1, as Lichtblick used before its change) on the `ws` package.
// Usage: node watch.mjs URL COUNT TOPIC...   Subscribes to the topics and prints one JSON line
// per channel advertised ({"advertise": ...}) and per message ({"topic", "message"}), then exits
// after COUNT messages of every topic (exit 0), or on an error or a close (exit 1).
// PP_SUBPROTOCOL offers another subprotocol instead (e.g. foxglove.sdk.v1, what Foxglove offers).
import wsProtocol from "@foxglove/ws-protocol";
import WebSocket from "ws";

const { FoxgloveClient } = wsProtocol;

const [url, countText, ...topics] = process.argv.slice(2);
const wanted = Number(countText);
const ws = new WebSocket(url, [process.env.PP_SUBPROTOCOL || FoxgloveClient.SUPPORTED_SUBPROTOCOL]);
ws.on("unexpected-response", (_request, response) => {
  console.error(`refused: HTTP ${response.statusCode} ${response.statusMessage}`);
  process.exit(1);
});
const client = new FoxgloveClient({ ws });
const topicOf = new Map();
const received = new Map(topics.map((t) => [t, 0]));
const decoder = new TextDecoder();

client.on("open", () => console.log(JSON.stringify({ open: ws.protocol })));
client.on("error", (error) => {
  console.error(`error: ${error?.message ?? error}`);
  process.exit(1);
});
client.on("close", () => {
  console.error("closed by the server");
  process.exit(1);
});
client.on("advertise", (channels) => {
  for (const channel of channels) {
    console.log(JSON.stringify({ advertise: channel }));
    if (received.has(channel.topic)) {
      topicOf.set(client.subscribe(channel.id), channel.topic);
    }
  }
});
client.on("message", ({ subscriptionId, data }) => {
  const topic = topicOf.get(subscriptionId);
  const message = JSON.parse(decoder.decode(data));
  console.log(JSON.stringify({ topic, message }));
  received.set(topic, received.get(topic) + 1);
  if ([...received.values()].every((n) => n >= wanted)) {
    ws.close();
    process.exit(0);
  }
});
