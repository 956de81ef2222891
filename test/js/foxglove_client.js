// A Foxglove WebSocket client built on @foxglove/ws-protocol's FoxgloveClient (the
// protocol's own TypeScript client): connect offering one subprotocol, subscribe to one
// topic, collect its sensor_msgs/FluidPressure messages for a while, print one JSON line.
//
//   node foxglove_client.js URL SUBPROTOCOL TOPIC SECONDS
//
// The line holds the negotiated subprotocol, the server's name, the channel's schema and
// each message's header stamp [ns] and fluid_pressure [Pa], decoded from the CDR payload.
// Exit status 0 when the connection opened, 1 when it closed or failed before SECONDS.
"use strict";
const { FoxgloveClient } = require("@foxglove/ws-protocol");
const WebSocket = require("ws");

const [url, subprotocol, topic, seconds] = process.argv.slice(2);
const ws = new WebSocket(url, [subprotocol]);
const client = new FoxgloveClient({ ws });
const out = { subprotocol: null, server: null, schemaName: null, stamps_ns: [], pressures_pa: [],
  error: null };
let channelId = null;

function finish(code) {
  process.stdout.write(JSON.stringify(out) + "\n");
  process.exit(code);
}

// the FluidPressure CDR payload: 4-byte encapsulation, stamp (int32 s, uint32 ns),
// frame_id (uint32 length with its NUL, bytes), fluid_pressure float64 aligned to 8
function decode(view) {
  const sec = view.getInt32(4, true);
  const nsec = view.getUint32(8, true);
  const len = view.getUint32(12, true);
  let pos = 16 + len;
  pos += (8 - ((pos - 4) % 8)) % 8;
  return [BigInt(sec) * 1000000000n + BigInt(nsec), view.getFloat64(pos, true)];
}

ws.on("open", () => { out.subprotocol = ws.protocol; });
client.on("error", (e) => { out.error = String(e && e.message ? e.message : e); });
client.on("close", () => finish(1));
client.on("serverInfo", (info) => { out.server = info.name; });
client.on("advertise", (channels) => {
  for (const c of channels) {
    if (c.topic === topic && channelId === null) {
      channelId = c.id;
      out.schemaName = c.schemaName;
      client.subscribe(c.id);
    }
  }
});
client.on("message", ({ data }) => {
  const [stamp, pressure] = decode(data);
  out.stamps_ns.push(stamp.toString());
  out.pressures_pa.push(pressure);
});
setTimeout(() => finish(out.subprotocol === null ? 1 : 0), Number(seconds) * 1000);
