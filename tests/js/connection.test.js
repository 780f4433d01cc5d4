// The link's pure parts (static/js/connection.js): websocket URLs, the reconnect backoff, the
// numbered input queue against a stand-in connection, and the link against a stand-in socket.
import { SERVER_VALUES } from "./server_values.js";
import assert from "node:assert/strict";
import { test } from "node:test";

const { Connection, FINAL_CLOSE_CODES, InputQueue, LinkState, PROTOCOL_VERSION, backoffDelay, resolveWsUrl } =
  await import("../../static/js/connection.js");

test("the version and the final close codes are the server's", () => {
  assert.equal(PROTOCOL_VERSION, SERVER_VALUES.protocol_version);
  assert.deepEqual([...FINAL_CLOSE_CODES], SERVER_VALUES.final_close_codes);
});

test("a websocket URL from a page-relative, http or ws one", () => {
  const loc = { protocol: "https:", host: "study.example:8443" };
  assert.equal(resolveWsUrl("/ws/trial/abc", loc), "wss://study.example:8443/ws/trial/abc");
  assert.equal(resolveWsUrl("ws/trial/abc", { protocol: "http:", host: "h" }), "ws://h/ws/trial/abc");
  assert.equal(resolveWsUrl("http://h/ws/x", loc), "ws://h/ws/x");
  assert.equal(resolveWsUrl("https://h/ws/x", loc), "wss://h/ws/x");
  assert.equal(resolveWsUrl("wss://other/ws/x", loc), "wss://other/ws/x");
});

test("the backoff doubles up to its cap, with ±25 % jitter", () => {
  const at = (r) => () => r;
  assert.equal(backoffDelay(1, { random: at(0.5) }), 500);
  assert.equal(backoffDelay(2, { random: at(0.5) }), 1000);
  assert.equal(backoffDelay(5, { random: at(0.5) }), 8000);
  assert.equal(backoffDelay(50, { random: at(0.5) }), 8000);
  assert.equal(backoffDelay(1, { random: at(0) }), 375);
  assert.equal(backoffDelay(1, { random: at(0.999999) }), 625);
  assert.equal(backoffDelay(3, { base: 100, max: 250, random: at(0.5) }), 250);
});

function stand_in(open = true) {
  return { isOpen: open, sent: [], send(m) { this.sent.push(m); return this.isOpen; } };
}

test("inputs are numbered, acknowledged, rejected and failed by seq", () => {
  const link = stand_in();
  const changes = [];
  const q = new InputQueue(link, { onChange: (e) => changes.push([e.seq, e.status]) });
  const a = q.send({ kind: "search" }, "Search");
  const b = q.send({ kind: "inquire", robot: "R1" }, "Status?");
  const c = q.send({ kind: "treat" }, "Treat");
  assert.deepEqual(link.sent.map((m) => [m.type, m.seq, m.input.kind]), [["input", 1, "search"], ["input", 2, "inquire"], ["input", 3, "treat"]]);
  assert.equal(q.ack({ seq: 1, tick: 7, accepted: true, reason: null }), a);
  assert.equal(a.tick, 7);
  q.ack({ seq: 2, tick: 8, accepted: false, reason: "busy" });
  q.error({ seq: 3, code: "bad_input", message: "bad input: kind" });
  assert.deepEqual([a.status, b.status, b.reason, c.status, c.reason], ["accepted", "rejected", "busy", "error", "bad input: kind"]);
  assert.equal(q.ack({ seq: 1, tick: 9, accepted: true }), null); // a repeat changes nothing
  assert.equal(q.pending.size, 0);
  assert.deepEqual(changes, [[1, "pending"], [2, "pending"], [3, "pending"], [1, "accepted"], [2, "rejected"], [3, "error"]]);
});

test("while not connected an input is unsent and takes no seq", () => {
  const q = new InputQueue(stand_in(false));
  const e = q.send({ kind: "search" });
  assert.deepEqual([e.seq, e.status, e.reason], [0, "unsent", "not connected"]);
  assert.equal(q.seq, 0);
});

test("after a lost link the unconfirmed inputs are sent again with their seq, numbering past last_seq", () => {
  const link = stand_in();
  const q = new InputQueue(link);
  q.send({ kind: "search" });
  q.send({ kind: "treat" });
  q.ack({ seq: 1, tick: 3, accepted: true });
  q.connectionLost();
  assert.equal(q.pending.get(2).status, "waiting");
  link.sent.length = 0;
  q.resync(10); // the server saw seq 10 from another tab of this trial
  assert.deepEqual(link.sent, [{ type: "input", seq: 2, input: { kind: "treat" } }]);
  assert.equal(q.send({ kind: "search" }).seq, 11);
  q.abandon();
  assert.equal(q.pending.size, 0);
});

class FakeSocket {
  static made = [];
  constructor(url) {
    this.url = url;
    this.readyState = 0;
    this.sent = [];
    FakeSocket.made.push(this);
  }
  send(text) { this.sent.push(JSON.parse(text)); }
  close() { this.readyState = 3; }
  open() { this.readyState = 1; this.onopen(); }
  receive(msg) { this.onmessage({ data: JSON.stringify(msg) }); }
  drop(code) { this.readyState = 3; this.onclose({ code, reason: "" }); }
}

test("the link sends versioned messages, stops for good on a final close code and retries on another", () => {
  const states = [];
  const got = [];
  const link = new Connection("ws://h/ws/trial/t", {
    onMessage: (m) => got.push(m.type),
    onState: (s, info) => states.push([s, info.code ?? null]),
  }, { WebSocketImpl: /** @type {any} */ (FakeSocket), pingInterval: 0, backoff: { base: 60_000 } });
  link.start();
  const ws = FakeSocket.made.at(-1);
  ws.open();
  assert.equal(link.send({ type: "ping" }), true);
  assert.deepEqual(ws.sent, [{ v: SERVER_VALUES.protocol_version, type: "ping" }]);
  ws.receive({ v: 1, type: "pong" });
  assert.deepEqual(got, ["pong"]);
  ws.drop(1006); // a lost link: a retry is scheduled
  assert.equal(link.state, LinkState.RECONNECTING);
  link.retryNow();
  const again = FakeSocket.made.at(-1);
  assert.notEqual(again, ws);
  again.open();
  again.drop(SERVER_VALUES.final_close_codes[0]);
  assert.equal(link.state, LinkState.CLOSED);
  assert.deepEqual(states.at(-1), [LinkState.CLOSED, SERVER_VALUES.final_close_codes[0]]);
  link.retryNow();
  assert.equal(FakeSocket.made.at(-1), again); // stopped: no new attempt
});
