// The participant's page: wires the websocket link, the map, the controls, the message log,
// the keyboard and the result screen. The server is the only authority: the page renders the
// view it is sent (including what the human can do now, and why not) and sends inputs.

import { Connection, InputQueue, LinkState } from "./connection.js";
import { Controls, actionState } from "./controls.js";
import { bindKeys } from "./keys.js";
import { _, said } from "./i18n.js";
import { STATUS_LABEL, SHELTER, VICTIM_COUNT, actionText, buildingStatus, clock, placeName } from "./labels.js";
import { MessageLog } from "./log.js";
import { MapView } from "./map.js";
import { ResultScreen } from "./result.js";
import { SERVER } from "./server.js";
import { $, byId } from "./dom.js";


/** @typedef {import("../../types/wire").HumanView} HumanView */
/** @typedef {import("../../types/wire").ServerMessage} ServerMessage */
/** @typedef {import("../../types/wire").ParticipantInput} ParticipantInput */

const INPUT_LABEL = {
  move: (i) => _("Walk to {place}", { place: placeName(i.target) }),
  search: () => _("Search & assess"),
  treat: () => _("Treat"),
  shut_gas: () => _("Shut down gas"),
  inquire: (i) => _("Status? to {robot}", { robot: i.robot }),
  instruct: (i) => _("Go! {robot} to Building {building}", { robot: i.robot, building: i.building }),
  present: () => _("Yes, I am here"),
};

export class PlayApp {
  /**
   * @param {HTMLElement} root  the page's #play
   * @param {{ wsUrl: string, token?: string, WebSocketImpl?: typeof WebSocket }} options
   */
  constructor(root, { wsUrl, token, WebSocketImpl }) {
    this.root = root;
    this.token = token;
    /** @type {HumanView | null} the view as the server last sent it */
    this.view = null;
    this.meta = null; // the state message's time_scale and tick_rate
    this.ackedTick = null; // the tick of the last ack
    this.paused = false;
    this.link = new Connection(
      wsUrl,
      { onMessage: (m) => this.onMessage(m), onState: (s, info) => this.onLink(s, info) },
      { WebSocketImpl },
    );
    this.inputs = new InputQueue(this.link, {
      storageKey: token ? `sartrust.seq.${token}` : null,
      onChange: (entry) => this.onInput(entry),
    });
    this.map = new MapView(byId("map", HTMLCanvasElement), {
      onPick: (target, e) => this.onPick(target, e),
      onHover: (target) => this.onHover(target),
    });
    this.controls = new Controls({
      onInquire: () => this.inquire(),
      onInstruct: () => this.instruct(),
      onAct: (kind) => this.act(kind),
      onMove: (target) => this.move(target),
      onSelect: (building) => {
        this.map.selected = building;
      },
    });
    this.log = new MessageLog({
      onResend: (again) => this.resend(again),
      onPoint: (building) => {
        this.map.pointed = building;
      },
    });
    this.result = new ResultScreen(root);
    $("retry-now").addEventListener("click", () => this.link.retryNow());
    const present = document.getElementById("presence-yes");
    if (present) present.addEventListener("click", () => this.answerPresence());
    bindKeys(this);
    window.sartrust = this; // for the browser tests and the curious experimenter
    this.link.start();
    this._countdown = setInterval(() => this._linkCountdown(), 250);
  }

  /** The outcome once the trial is over, else null. */
  get ended() {
    return this.result.outcome;
  }

  /** The input kinds that are commands to a robot, as the server's view names them. */
  get commands() {
    return Object.keys((this.view && this.view.commands) || {});
  }

  // -- incoming ----------------------------------------------------------------------------
  /** @param {ServerMessage} msg */
  onMessage(msg) {
    if (!msg || typeof msg !== "object") return;
    switch (msg.type) {
      case "state":
        this.meta = { timeScale: msg.time_scale, tickRate: msg.tick_rate };
        this.view = /** @type {HumanView} */ (/** @type {unknown} */ (msg.view));
        this.paused = msg.status === SERVER.paused_status;
        this.inputs.resync(msg.last_seq);
        this.map.setState(this.view, {
          time: msg.time ?? this.view.time,
          timeScale: this.meta.timeScale,
          tickRate: this.meta.tickRate,
        });
        this.log.reset();
        this.controls.setup(this.view);
        this.render(true);
        if (this.view.outcome) this.showResult(this.view.outcome);
        else if (msg.status === SERVER.ended_status || SERVER.stopped_statuses.includes(msg.status)) {
          this.showResult(null, msg.status);
        }
        break;
      case "tick":
        if (!this.view) return;
        Object.assign(this.view, msg.patch || {});
        if (msg.tick !== undefined) this.view.tick = msg.tick;
        if (msg.time !== undefined) this.view.time = msg.time;
        this.map.tick(this.view, msg.time ?? this.view.time, msg.tick !== this.ackedTick);
        if (this.paused) {
          this.paused = false; // a tick means it runs again
          this._linkView();
          this.renderControls();
        }
        this.render(false, msg.patch || {});
        if (this.view.outcome && !this.ended) this.showResult(this.view.outcome);
        break;
      case "ack":
        this.ackedTick = msg.tick; // its tick follows; it may have run early
        this.inputs.ack(msg);
        break;
      case "error":
        if (msg.seq !== undefined && msg.seq !== null && this.inputs.error(msg)) break;
        if (SERVER.final_error_codes.includes(msg.code)) {
          this.closedReason = said(msg.message) || _("This trial is not available.");
        }
        this.say("human-feedback", _("Server: {message}", { message: said(msg.message) || msg.code }), "bad");
        break;
      case "resumed":
        this.paused = false;
        this._linkView();
        this.renderControls();
        break;
      case "ended":
        this.showResult(msg.outcome || (this.view && this.view.outcome) || null, msg.status);
        break;
      default:
        break; // pong and future types
    }
  }

  onLink(state, info) {
    this.linkInfo = info || {};
    if (state === LinkState.RECONNECTING) this.inputs.connectionLost();
    if (state === LinkState.CLOSED && !this.ended) this.inputs.abandon();
    this._linkView();
    this.renderControls();
  }

  _linkCountdown() {
    if (this.link.state === LinkState.RECONNECTING && this.linkInfo && this.linkInfo.retryAt) {
      this._linkView();
    }
  }

  _linkView() {
    const el = $("link-state");
    const text = $("link-text");
    const retry = $("retry-now");
    const overlay = $("map-overlay");
    const overlayText = $("map-overlay-text");
    /** @type {string} the link's state, or ended or paused */
    let state = this.link.state;
    let label;
    let cover = null;
    retry.hidden = true;
    if (this.ended) {
      state = "ended";
      label = _("Trial over");
    } else if (state === LinkState.OPEN) {
      if (!this.view) label = _("Connected, loading…");
      else if (this.paused) {
        state = "paused";
        label = _("Paused");
        cover = _("Paused");
      } else label = _("Live");
    } else if (state === LinkState.CONNECTING) {
      label = _("Connecting…");
    } else if (state === LinkState.RECONNECTING) {
      const info = this.linkInfo || {};
      if (info.connecting || !info.retryAt) label = _("Reconnecting…");
      else {
        const s = Math.max(0, Math.ceil((info.retryAt - Date.now()) / 1000));
        label = _("Connection lost — retrying in {s} s", { s });
        retry.hidden = false;
      }
      cover = _("Connection lost — reconnecting… The game waits for you.");
    } else {
      label = _("Disconnected");
      cover = this.closedReason || said(this.linkInfo && this.linkInfo.reason) || _("This trial is not available.");
    }
    el.dataset.state = state;
    text.textContent = label;
    overlay.hidden = !cover || !!this.ended;
    overlayText.textContent = cover || "";
    this.map.setRunning(state === LinkState.OPEN && !this.paused);
  }

  // -- outgoing ----------------------------------------------------------------------------
  /** @param {ParticipantInput} input */
  send(input) {
    if (this.ended) return null;
    if (this.paused) {
      this.say("human-feedback", _("The game is paused."), "bad");
      return null;
    }
    return this.inputs.send(input, (INPUT_LABEL[input.kind] || (() => input.kind))(input));
  }

  onInput(entry) {
    const command = this.commands.includes(entry.input.kind);
    const box = command ? "cmd-feedback" : "human-feedback";
    if (entry.status === "pending") {
      this.say(box, _("{label} — sending…", { label: entry.label }), "pending");
      if (command) this.log.pendingCommand(entry, this._commandText(entry.input));
    } else if (entry.status === "accepted") {
      this.say(box, `${entry.label} ✓`, "ok");
    } else if (entry.status === "rejected") {
      const reason = said(entry.reason) || _("not possible now");
      this.say(box, _("{label}: {reason}", { label: entry.label, reason }), "bad");
    } else if (entry.status === "error") {
      this.say(box, _("{label} failed: {reason}", { label: entry.label, reason: said(entry.reason) }), "bad");
    } else if (entry.status === "waiting") {
      this.say(box, _("{label} — will be sent again when the connection is back…", { label: entry.label }), "pending");
    } else if (entry.status === "unknown") {
      this.say(box, _("{label}: not confirmed ({reason}).", { label: entry.label, reason: said(entry.reason) }), "bad");
    } else if (entry.status === "unsent") {
      this.say(box, _("{label}: not sent — not connected.", { label: entry.label }), "bad");
    }
    if (entry.status !== "pending" && entry.status !== "waiting") this.log.settle(entry.seq);
    this.renderControls();
  }

  /** What a command will read as in the log (the server's wording, sent with the view). */
  _commandText(input) {
    const words = (this.view && this.view.commands) || {};
    const template = words[input.kind] || input.kind;
    return template.replace("{building}", String(input.building));
  }

  say(id, text, kind) {
    const el = $(id);
    el.textContent = text;
    el.dataset.kind = kind;
  }

  inquire(robot = this.controls.robot) {
    return this.send({ kind: "inquire", robot });
  }

  instruct(robot = this.controls.robot, building = this.controls.building) {
    if (!building) return null;
    return this.send({ kind: "instruct", robot, building });
  }

  resend({ robot, building }) {
    this.controls.selectRobot(robot);
    this.controls.selectBuilding(building);
    return this.instruct(robot, building);
  }

  /** A sub-task (search, treat, shut_gas), unless the view says it cannot apply: then why. */
  act(kind) {
    if (!this.view) return null;
    const can = actionState(this.view, kind);
    if (!can.ok) {
      this.say("human-feedback", said(can.reason), "bad");
      return null;
    }
    return this.send({ kind });
  }

  move(target) {
    if (!this.view) return null;
    const can = actionState(this.view, "move", target);
    if (!can.ok) {
      this.say("human-feedback", said(can.reason), "bad");
      return null;
    }
    return this.send({ kind: "move", target });
  }

  onPick(target, e) {
    if (e.shiftKey && target !== SHELTER) {
      this.controls.selectBuilding(target);
      this.instruct();
    } else {
      this.move(target);
    }
  }

  onHover(target) {
    const canvas = $("map");
    if (target === null || !this.view) {
      canvas.title = "";
      return;
    }
    if (target === SHELTER) canvas.title = _("Shelter — click to walk there");
    else {
      const b = this.view.buildings.find((x) => x.id === target);
      let gas = "";
      const g = this.view.gas;
      if (g && g.building === target) {
        if (g.shut) gas = _(", gas leak shut");
        else if (typeof g.density === "number") {
          const density = Math.round(100 * g.density);
          gas = g.source === "shown" || typeof g.as_of !== "number"
            ? _(", gas leak {density}%", { density })
            : _(", gas leak {density}% as of {time}", { density, time: clock(g.as_of) });
        } else gas = _(", gas leak");
      }
      canvas.title = _("Building {building}: {status}{gas} — click to walk there, Shift+click to send {robot}", {
        building: target, status: STATUS_LABEL[buildingStatus(b)], gas, robot: this.controls.robot,
      });
    }
  }

  // -- rendering ---------------------------------------------------------------------------
  renderControls() {
    const open = this.link.isOpen && !!this.view && !this.ended && !this.paused;
    let blocked = null;
    if (!open) blocked = this.ended ? _("The trial has ended.") : this.paused ? _("The game is paused.") : _("Not connected.");
    this.controls.render(this.view, blocked);
  }

  render(full, patch = {}) {
    const v = this.view;
    if (full || "time_left" in patch || "time" in patch) this.controls.renderTimer(v);
    if (full || "human" in patch || "buildings" in patch || "gas" in patch || "outcome" in patch) {
      this.controls.renderActivity(v);
      this._summary();
    }
    if (["human", "buildings", "actions", "outcome"].some((k) => k in patch) || full) {
      this.renderControls();
    }
    if (full || "messages" in patch) {
      const added = this.log.render(v, { ended: !!this.ended, commands: this.commands });
      if (added && this.ended) this.result.words(v);
    }
    if (full || "presence" in patch || "outcome" in patch) this._presence(v.presence);
    if (full) this._linkView();
    this.root.dataset.tick = String(v.tick ?? "");
  }

  /** The in-game attention question ("are you still there?") while the view has one open. */
  _presence(open) {
    const box = document.getElementById("presence");
    if (!box) return;
    const show = !!open && !this.ended;
    if (show && box.hidden) {
      box.hidden = false;
      box.dataset.index = String(open.index);
      $("presence-yes").focus();
    } else if (!show && !box.hidden) {
      box.hidden = true;
    }
  }

  /** "Yes, I am here": the answer is an input of the game, logged with its tick. */
  answerPresence() {
    if (this.send({ kind: "present" }) !== null) $("presence").hidden = true;
  }

  _summary() {
    const v = this.view;
    const parts = v.buildings.map((b) => {
      let s = _("Building {building}: {status}", { building: b.id, status: STATUS_LABEL[buildingStatus(b)] });
      if (b.victims && b.victims.length) {
        const counts = {};
        for (const x of b.victims) counts[x.state] = (counts[x.state] || 0) + 1;
        const count = ([k, n]) => (VICTIM_COUNT[k] ? VICTIM_COUNT[k](n) : `${n} ${k}`);
        s += ` (${Object.entries(counts).map(count).join(", ")})`;
      }
      return s;
    });
    if (v.gas) {
      const building = v.gas.building;
      const density = typeof v.gas.density === "number" ? Math.round(100 * v.gas.density) : null;
      let gas;
      if (v.gas.shut) gas = _("Gas leak in Building {building} is shut", { building });
      else if (density === null) gas = _("Gas leak in Building {building}", { building });
      else if (v.gas.source !== "shown" && typeof v.gas.as_of === "number") {
        gas = _("Gas leak in Building {building} at {density}% (as of {time})", { building, density, time: clock(v.gas.as_of) });
      } else gas = _("Gas leak in Building {building} at {density}%", { building, density });
      parts.push(gas);
    }
    const text = `${parts.join(". ")}. ${actionText(v.human)}.`;
    $("map").setAttribute("aria-label", _("Map. {summary}", { summary: text }));
    const summary = $("map-summary");
    if (summary.textContent !== text) summary.textContent = text;
  }

  // -- the end -----------------------------------------------------------------------------
  showResult(outcome, status = SERVER.ended_status) {
    if (this.ended) return;
    this.result.show(this.view, outcome, status, this.commands);
    // Keep listening a moment: the last tick's messages (an apology, say) may still come.
    this.link.finish(3000);
    this.renderControls();
    this._linkView();
    if (this.view) this.log.render(this.view, { ended: true, commands: this.commands });
  }
}
