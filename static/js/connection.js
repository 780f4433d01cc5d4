// The websocket link to the trial room: versioned messages, automatic reconnect with
// exponential backoff (plus jitter), keep-alive pings and numbered inputs.
//
// The server resumes a trial with a full `state` message on every (re)connect, so the client
// never has to replay anything: it only has to reconnect and re-render.

import { N_ } from "./i18n.js";
import { SERVER } from "./server.js";

export const PROTOCOL_VERSION = SERVER.protocol_version;

/** Close codes after which reconnecting is pointless (docs/protocol.md), as the server says. */
export const FINAL_CLOSE_CODES = new Set(SERVER.final_close_codes);

/** @typedef {"connecting" | "open" | "reconnecting" | "closed"} LinkStateName */
/**
 * What a state change tells besides the state: the attempt, the delay and time of the next
 * retry, whether an attempt is under way, or the close code and reason of a final close.
 * @typedef {{ attempt?: number, delay?: number, retryAt?: number, connecting?: boolean,
 *             suspended?: boolean, code?: number, reason?: string }} LinkInfo
 */
/**
 * @typedef {object} LinkHandlers
 * @property {(msg: any) => void} [onMessage]  every message received (parsed JSON)
 * @property {(state: LinkStateName, info: LinkInfo) => void} [onState]  every state change
 */
/**
 * @typedef {object} LinkOptions
 * @property {typeof WebSocket} [WebSocketImpl]  the WebSocket class (tests pass a fake)
 * @property {number} [pingInterval]  ms between pings (0: none)
 * @property {{ base?: number, max?: number }} [backoff]  reconnect delays (ms)
 */

/** @type {Readonly<{ CONNECTING: "connecting", OPEN: "open", RECONNECTING: "reconnecting", CLOSED: "closed" }>} */
export const LinkState = Object.freeze({
  CONNECTING: "connecting",
  OPEN: "open",
  RECONNECTING: "reconnecting",
  CLOSED: "closed", // for good: the trial ended or the server refused us
});

/** Absolute ws:// or wss:// URL for `url`, which may be relative to the page. */
export function resolveWsUrl(url, loc = window.location) {
  if (/^wss?:\/\//.test(url)) return url;
  const scheme = loc.protocol === "https:" ? "wss:" : "ws:";
  if (/^https?:\/\//.test(url)) return url.replace(/^http/, "ws");
  const path = url.startsWith("/") ? url : `/${url}`;
  return `${scheme}//${loc.host}${path}`;
}

/** Backoff delay (ms) before reconnect attempt `attempt` (1, 2, ...). */
export function backoffDelay(attempt, { base = 500, max = 8000, random = Math.random } = {}) {
  const exp = Math.min(max, base * 2 ** Math.max(0, attempt - 1));
  return Math.round(exp * (0.75 + 0.5 * random()));
}

export class Connection {
  /**
   * @param {string} url  absolute websocket URL
   * @param {LinkHandlers} handlers
   * @param {LinkOptions} options
   */
  constructor(url, handlers = {}, options = {}) {
    this.url = url;
    /** @type {(msg: any) => void} */
    this.onMessage = handlers.onMessage || (() => {});
    /** @type {(state: LinkStateName, info: LinkInfo) => void} */
    this.onState = handlers.onState || (() => {});
    this.WebSocketImpl = options.WebSocketImpl || window.WebSocket;
    this.pingInterval = options.pingInterval ?? 15000;
    this.backoff = options.backoff || {};
    /** @type {WebSocket | null} */
    this.ws = null;
    this.attempt = 0;
    /** @type {LinkStateName} */
    this.state = LinkState.CONNECTING;
    this.stopped = false;
    this.suspended = false;
    this.finishing = false;
    /** @type {ReturnType<typeof setTimeout> | undefined} */
    this._retryTimer = undefined;
    /** @type {ReturnType<typeof setTimeout> | undefined} */
    this._finishTimer = undefined;
    /** @type {ReturnType<typeof setInterval> | undefined} */
    this._pingTimer = undefined;
    /** @type {number | null} */
    this.retryAt = null;
  }

  start() {
    this.stopped = false;
    this._open();
  }

  /** Stop for good (the trial ended): no reconnect. */
  stop() {
    this.stopped = true;
    clearTimeout(this._retryTimer);
    clearInterval(this._pingTimer);
    if (this.ws && this.ws.readyState <= 1) this.ws.close(1000, "done");
    this._setState(LinkState.CLOSED);
  }

  /** The trial is over: never reconnect, and close the socket after `lingerMs`. */
  finish(lingerMs = 0) {
    this.finishing = true;
    clearTimeout(this._finishTimer);
    this._finishTimer = setTimeout(() => this.stop(), lingerMs);
  }

  /** Close the link for a while (the window is too small): the server pauses the game as
   * for a lost connection; nothing reconnects until `resume()`, and what is pending waits. */
  suspend() {
    if (this.stopped || this.suspended) return;
    this.suspended = true;
    clearTimeout(this._retryTimer);
    clearInterval(this._pingTimer);
    if (this.ws) {
      const old = this.ws;
      this.ws = null; // its handlers ignore it from now on
      old.close(1000, "suspended");
    }
    this._setState(LinkState.RECONNECTING, { suspended: true });
  }

  /** Reconnect after `suspend()`. */
  resume() {
    if (!this.suspended) return;
    this.suspended = false;
    if (!this.stopped) this._open();
  }

  /** Reconnect now (the "retry now" link while waiting). */
  retryNow() {
    if (this.stopped || this.suspended || this.ws) return; // open, or an attempt is under way
    clearTimeout(this._retryTimer);
    this._open();
  }

  get isOpen() {
    return !!this.ws && this.ws.readyState === 1;
  }

  /**
   * Send one message (the version is added); false when not connected.
   * @param {Omit<import("../../types/wire").InputMessage, "v"> | Omit<import("../../types/wire").PingMessage, "v">} message
   */
  send(message) {
    if (!this.isOpen) return false;
    this.ws.send(JSON.stringify({ v: PROTOCOL_VERSION, ...message }));
    return true;
  }

  /**
   * @param {LinkStateName} state
   * @param {LinkInfo} [info]
   */
  _setState(state, info = {}) {
    this.state = state;
    this.onState(state, info);
  }

  _open() {
    clearTimeout(this._retryTimer);
    this._setState(this.attempt === 0 ? LinkState.CONNECTING : LinkState.RECONNECTING, {
      attempt: this.attempt,
      connecting: true,
    });
    if (this.ws) {
      const old = this.ws;
      this.ws = null; // its handlers ignore it from now on
      old.close();
    }
    let ws;
    try {
      ws = new this.WebSocketImpl(this.url);
    } catch (err) {
      this._scheduleRetry();
      return;
    }
    this.ws = ws;
    ws.onopen = () => {
      if (this.ws !== ws) return;
      this._setState(LinkState.OPEN);
      clearInterval(this._pingTimer);
      if (this.pingInterval > 0) {
        this._pingTimer = setInterval(() => this.send({ type: "ping" }), this.pingInterval);
      }
    };
    ws.onmessage = (event) => {
      if (this.ws !== ws) return;
      let msg;
      try {
        msg = JSON.parse(event.data);
      } catch {
        console.warn("sartrust: ignoring a message that is not JSON", event.data);
        return;
      }
      // A full state means the room accepted us: the next loss starts the backoff afresh.
      if (msg && msg.type === "state") this.attempt = 0;
      this.onMessage(msg);
    };
    ws.onclose = (event) => {
      if (this.ws !== ws) return;
      clearInterval(this._pingTimer);
      this.ws = null;
      if (this.stopped) return;
      if (this.finishing) {
        this.stop();
        return;
      }
      // an unknown trial, or one invalid or interrupted, is final
      if (event && FINAL_CLOSE_CODES.has(event.code)) {
        this.stopped = true;
        this._setState(LinkState.CLOSED, { code: event.code, reason: event.reason });
        return;
      }
      this._scheduleRetry();
    };
    ws.onerror = () => {
      // onclose follows and schedules the retry
    };
  }

  _scheduleRetry() {
    if (this.suspended) return;
    this.attempt += 1;
    const delay = backoffDelay(this.attempt, this.backoff);
    this.retryAt = Date.now() + delay;
    this._setState(LinkState.RECONNECTING, { attempt: this.attempt, delay, retryAt: this.retryAt });
    this._retryTimer = setTimeout(() => this._open(), delay);
  }
}

/**
 * Numbered inputs with their fate: pending until the server's `ack` (accepted or rejected)
 * or `error` for that seq. Seq numbers increase within the trial: after a (re)connect they
 * continue from the server's `last_seq` (and from this tab's own record, in sessionStorage).
 * Inputs still unacknowledged when the link drops are re-sent with the same seq once the
 * server has sent its new `state`: the server applies a seq at most once and answers a repeat
 * with the original ack, so nothing is lost and nothing happens twice.
 */
/**
 * One input and its fate so far.
 * @typedef {object} InputEntry
 * @property {number} seq  its number (0 while unsent)
 * @property {import("../../types/wire").ParticipantInput} input  the input, as the server accepts it
 * @property {string} label  what the page calls it
 * @property {"unsent" | "pending" | "waiting" | "accepted" | "rejected" | "error" | "unknown"} status
 * @property {string} reason  why it was rejected or failed
 * @property {number} sentAt  Date.now() when it was first sent
 * @property {number} [tick]  the tick it was applied at (once acknowledged)
 */

export class InputQueue {
  /**
   * @param {Connection} connection
   * @param {{ storageKey?: string | null, onChange?: (entry: InputEntry) => void }} options
   */
  constructor(connection, { storageKey = null, onChange = () => {} } = {}) {
    this.connection = connection;
    this.storageKey = storageKey;
    this.onChange = onChange;
    /** @type {Map<number, InputEntry>} seq -> entry, in sending order */
    this.pending = new Map();
    this.seq = 0;
    if (storageKey) {
      try {
        this.seq = Number(window.sessionStorage.getItem(storageKey)) || 0;
      } catch {
        /* storage may be off */
      }
    }
  }

  _remember() {
    if (!this.storageKey) return;
    try {
      window.sessionStorage.setItem(this.storageKey, String(this.seq));
    } catch {
      /* ignore */
    }
  }

  /** Send `input` (the engine's dict form); returns its entry (status "pending" or "unsent"). */
  /**
   * @param {InputEntry["input"]} input
   * @param {string} [label]
   * @returns {InputEntry}
   */
  send(input, label = "") {
    /** @type {InputEntry} */
    const entry = { seq: 0, input, label, status: "unsent", reason: "", sentAt: Date.now() };
    if (!this.connection.isOpen) {
      entry.reason = N_("not connected");
      this.onChange(entry);
      return entry;
    }
    this.seq += 1;
    this._remember();
    entry.seq = this.seq;
    entry.status = "pending";
    this.pending.set(entry.seq, entry);
    this.connection.send({ type: "input", seq: entry.seq, input });
    this.onChange(entry);
    return entry;
  }

  /** A full `state` arrived: continue numbering past `last_seq`, re-send what is unconfirmed. */
  resync(lastSeq) {
    if (typeof lastSeq === "number" && lastSeq > this.seq) {
      this.seq = lastSeq;
      this._remember();
    }
    for (const entry of this.pending.values()) {
      if (entry.status === "waiting") {
        entry.status = "pending";
        this.connection.send({ type: "input", seq: entry.seq, input: entry.input });
        this.onChange(entry);
      }
    }
  }

  /** Apply an `ack` message; returns the entry or null. */
  ack(msg) {
    const entry = this.pending.get(msg.seq);
    if (!entry) return null;
    this.pending.delete(msg.seq);
    entry.status = msg.accepted === false ? "rejected" : "accepted";
    entry.reason = msg.reason || "";
    entry.tick = msg.tick;
    this.onChange(entry);
    return entry;
  }

  /** Apply an `error` message that names a seq; returns the entry or null. */
  error(msg) {
    const entry = this.pending.get(msg.seq);
    if (!entry) return null;
    this.pending.delete(msg.seq);
    entry.status = "error";
    entry.reason = msg.message || msg.code || "error";
    this.onChange(entry);
    return entry;
  }

  /** The link dropped: what is pending waits to be re-sent after the reconnect. */
  connectionLost() {
    for (const entry of this.pending.values()) {
      if (entry.status === "pending") {
        entry.status = "waiting";
        this.onChange(entry);
      }
    }
  }

  /** The trial is over for good: nothing pending will be confirmed. */
  abandon() {
    for (const entry of this.pending.values()) {
      entry.status = "unknown";
      entry.reason = N_("the trial ended before the server confirmed it");
      this.onChange(entry);
    }
    this.pending.clear();
  }
}
