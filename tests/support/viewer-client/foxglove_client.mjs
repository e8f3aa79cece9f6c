// A real Foxglove WebSocket client of drow's viewer, for the test suite: Foxglove's own client
// library (@foxglove/ws-protocol) over the `ws` package, speaking the SDK server's subprotocol.
// Subscribes to every channel, decodes each protobuf message with the schema the server
// advertised (protobufjs, from the FileDescriptorSet) and each JSON one with JSON.parse, and
// prints one JSON summary: the channels (topic, encoding, schema name), messages per topic and
// the first decoded message of each topic.
//
//   node foxglove_client.mjs ws://127.0.0.1:8765 SECONDS
import wsProtocol from "@foxglove/ws-protocol";
import protobuf from "protobufjs";
import descriptor from "protobufjs/ext/descriptor/index.js";
import WebSocket from "ws";

const { FoxgloveClient } = wsProtocol;

const [url, seconds = "5"] = process.argv.slice(2);
if (!url) {
  console.error("usage: node foxglove_client.mjs WS_URL [SECONDS]");
  process.exit(2);
}

const channels = new Map(); // channel id -> { topic, encoding, schemaName, decode }
const bySubscription = new Map();
const counts = {};
const first = {};
const errors = [];
let serverName = null;

function decoderFor(channel) {
  if (channel.encoding === "json") {
    const text = new TextDecoder();
    return (bytes) => JSON.parse(text.decode(bytes));
  }
  if (channel.encoding === "protobuf") {
    const set = descriptor.FileDescriptorSet.decode(Buffer.from(channel.schema, "base64"));
    const root = protobuf.Root.fromDescriptor(set);
    const type = root.lookupType(channel.schemaName);
    return (bytes) => type.toObject(type.decode(bytes), { defaults: false, longs: Number });
  }
  throw new Error(`channel ${channel.topic}: unexpected encoding ${channel.encoding}`);
}

const client = new FoxgloveClient({ ws: new WebSocket(url, ["foxglove.sdk.v1"]) });
client.on("serverInfo", (info) => { serverName = info.name; });
client.on("error", (e) => errors.push(String(e?.message ?? e)));
client.on("advertise", (advertised) => {
  for (const c of advertised) {
    try {
      channels.set(c.id, { topic: c.topic, encoding: c.encoding, schemaName: c.schemaName, decode: decoderFor(c) });
      bySubscription.set(client.subscribe(c.id), c.id);
    } catch (e) {
      errors.push(`${c.topic}: ${e.message}`);
    }
  }
});
client.on("message", ({ subscriptionId, data }) => {
  const channel = channels.get(bySubscription.get(subscriptionId));
  if (!channel) return;
  counts[channel.topic] = (counts[channel.topic] ?? 0) + 1;
  try {
    const message = channel.decode(new Uint8Array(data.buffer, data.byteOffset, data.byteLength));
    if (!(channel.topic in first)) first[channel.topic] = message;
  } catch (e) {
    errors.push(`${channel.topic}: cannot decode: ${e.message}`);
  }
});

setTimeout(() => {
  const summary = {
    server: serverName,
    channels: [...channels.values()].map(({ topic, encoding, schemaName }) => ({ topic, encoding, schemaName })),
    counts,
    first,
    errors,
  };
  process.stdout.write(JSON.stringify(summary) + "\n");
  client.close();
  process.exit(0);
}, Number(seconds) * 1000);
