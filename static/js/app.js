// The participant's page: wires the websocket link, the map, the two panels, the message log,
// the keyboard shortcuts and the result screen. The server is the only authority: the page
// renders the view it is sent and sends inputs; a button is disabled only when the engine
// would reject the input anyway.

import { Connection, InputQueue, LinkState } from "./connection.js";
import { MapView } from "./map.js";
import {
  HUMAN,
  OUTCOME_REASON,
  REPAIR_LABEL,
  SHELTER,
  STATUS_LABEL,
  actionText,
  buildingStatus,
  clock,
  commandCount,
  humanAbilities,
  messageBuilding,
  messageConfidence,
  placeName,
  resendTarget,
} from "./model.js";

const $ = (id) => document.getElementById(id);

const INPUT_LABEL = {
  move: (i) => `Walk to ${placeName(i.target)}`,
  search: () => "Search & assess",
  treat: () => "Treat",
  shut_gas: () => "Shut down gas",
  inquire: (i) => `Status? to ${i.robot}`,
  instruct: (i) => `Go! ${i.robot} to Building ${i.building}`,
};

export class PlayApp {
  constructor(root, { wsUrl, token, WebSocketImpl } = {}) {
    this.root = root;
    this.token = token;
    this.view = null;
    this.meta = { timeScale: 1, tickRate: 10 };
    this.ended = null; // outcome once the trial is over
    this.paused = false;
    this.renderedMessages = 0;
    this.pendingCommands = new Map(); // seq -> <li>
    this.link = new Connection(
      wsUrl,
      { onMessage: (m) => this.onMessage(m), onState: (s, info) => this.onLink(s, info) },
      { WebSocketImpl },
    );
    this.inputs = new InputQueue(this.link, {
      storageKey: token ? `sartrust.seq.${token}` : null,
      onChange: (entry) => this.onInput(entry),
    });
    this.map = new MapView($("map"), {
      onPick: (target, e) => this.onPick(target, e),
      onHover: (target) => this.onHover(target),
    });
    this._bind();
    this._keys();
    window.sartrust = this; // for the browser tests and the curious experimenter
    this.link.start();
    this._countdown = setInterval(() => this._linkCountdown(), 250);
  }

  // -- incoming ----------------------------------------------------------------------------
  onMessage(msg) {
    if (!msg || typeof msg !== "object") return;
    switch (msg.type) {
      case "state":
        this.meta = { timeScale: msg.time_scale || 1, tickRate: msg.tick_rate || 10 };
        this.view = msg.view;
        this.paused = msg.status === "paused";
        this.inputs.resync(msg.last_seq);
        this.map.setState(this.view, {
          time: msg.time ?? this.view.time,
          timeScale: this.meta.timeScale,
          tickRate: this.meta.tickRate,
        });
        this.renderedMessages = 0;
        $("log").replaceChildren(...[...this.pendingCommands.values()]);
        this._setupControls();
        this.render(true);
        if (this.view.outcome) this.showResult(this.view.outcome);
        else if (["ended", "invalid", "interrupted"].includes(msg.status)) {
          this.showResult(null, msg.status);
        }
        break;
      case "tick":
        if (!this.view) return;
        Object.assign(this.view, msg.patch || {});
        if (msg.tick !== undefined) this.view.tick = msg.tick;
        if (msg.time !== undefined) this.view.time = msg.time;
        this.map.tick(this.view, msg.time ?? this.view.time);
        if (this.paused) {
          this.paused = false; // a tick means it runs again
          this._linkView();
          this.renderControls();
        }
        this.render(false, msg.patch || {});
        if (this.view.outcome && !this.ended) this.showResult(this.view.outcome);
        break;
      case "ack":
        this.inputs.ack(msg);
        break;
      case "error":
        if (msg.seq !== undefined && msg.seq !== null && this.inputs.error(msg)) break;
        if (msg.code === "unknown_trial" || msg.code === "trial_closed") {
          this.closedReason = msg.message || "This trial is not available.";
        }
        this.flash($("human-feedback"), `Server: ${msg.message || msg.code}`, "bad");
        break;
      case "paused":
        this.paused = true;
        this.pauseReason = msg.reason || "";
        this._linkView();
        this.renderControls();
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
    let state = this.link.state;
    let label;
    let cover = null;
    retry.hidden = true;
    if (this.ended) {
      state = "ended";
      label = "Trial over";
    } else if (state === LinkState.OPEN) {
      if (!this.view) label = "Connected, loading…";
      else if (this.paused) {
        state = "paused";
        label = "Paused";
        cover = this.pauseReason ? `Paused — ${this.pauseReason}` : "Paused";
      } else label = "Live";
    } else if (state === LinkState.CONNECTING) {
      label = "Connecting…";
    } else if (state === LinkState.RECONNECTING) {
      const info = this.linkInfo || {};
      if (info.connecting || !info.retryAt) label = "Reconnecting…";
      else {
        const s = Math.max(0, Math.ceil((info.retryAt - Date.now()) / 1000));
        label = `Connection lost — retrying in ${s} s`;
        retry.hidden = false;
      }
      cover = "Connection lost — reconnecting… The game waits for you.";
    } else {
      label = "Disconnected";
      cover = this.closedReason || (this.linkInfo && this.linkInfo.reason) || "This trial is not available.";
    }
    el.dataset.state = state;
    text.textContent = label;
    overlay.hidden = !cover || !!this.ended;
    overlayText.textContent = cover || "";
    this.map.setRunning(state === LinkState.OPEN && !this.paused);
  }

  // -- outgoing ----------------------------------------------------------------------------
  send(input) {
    if (this.ended) return null;
    if (this.paused) {
      this.flash($("human-feedback"), "The game is paused.", "bad");
      return null;
    }
    const entry = this.inputs.send(input, (INPUT_LABEL[input.kind] || (() => input.kind))(input));
    return entry;
  }

  onInput(entry) {
    const command = entry.input.kind === "inquire" || entry.input.kind === "instruct";
    const box = command ? $("cmd-feedback") : $("human-feedback");
    if (entry.status === "pending") {
      this.flash(box, `${entry.label} — sending…`, "pending");
      if (command && !this.pendingCommands.has(entry.seq)) this._pendingCommand(entry);
    } else if (entry.status === "accepted") {
      this.flash(box, `${entry.label} ✓`, "ok");
    } else if (entry.status === "rejected") {
      this.flash(box, `${entry.label}: ${entry.reason || "not possible now"}`, "bad");
    } else if (entry.status === "error") {
      this.flash(box, `${entry.label} failed: ${entry.reason}`, "bad");
    } else if (entry.status === "waiting") {
      this.flash(box, `${entry.label} — will be sent again when the connection is back…`, "pending");
    } else if (entry.status === "unknown") {
      this.flash(box, `${entry.label}: not confirmed (${entry.reason}).`, "bad");
    } else if (entry.status === "unsent") {
      this.flash(box, `${entry.label}: not sent — not connected.`, "bad");
    }
    const settled = entry.status !== "pending" && entry.status !== "waiting";
    if (settled && this.pendingCommands.has(entry.seq)) {
      this.pendingCommands.get(entry.seq).remove();
      this.pendingCommands.delete(entry.seq);
      this._logEmpty();
    }
    this.renderControls();
  }

  _pendingCommand(entry) {
    const li = document.createElement("li");
    li.className = "msg msg-human msg-pending";
    li.innerHTML = `<div class="msg-meta"><span class="who who-h">You</span> → <span class="who who-r"></span>
      <span class="sending">sending…</span></div><p class="msg-text"></p>`;
    li.querySelector(".who-r").textContent = entry.input.robot;
    li.querySelector(".msg-text").textContent =
      entry.input.kind === "inquire" ? "Status?" : `Go to Building ${entry.input.building}.`;
    $("log").append(li);
    this.pendingCommands.set(entry.seq, li);
    this._logEmpty();
    this._scrollLog(true);
  }

  flash(el, text, kind) {
    el.textContent = text;
    el.dataset.kind = kind;
  }

  // -- controls ----------------------------------------------------------------------------
  _bind() {
    $("btn-status").addEventListener("click", () => this.inquire());
    $("btn-go").addEventListener("click", () => this.instruct());
    $("btn-search").addEventListener("click", () => this.act("search"));
    $("btn-treat").addEventListener("click", () => this.act("treat"));
    $("btn-shut").addEventListener("click", () => this.act("shut_gas"));
    $("cmd-building").addEventListener("change", () => {
      this.map.selected = Number($("cmd-building").value);
    });
    $("retry-now").addEventListener("click", () => this.link.retryNow());
    // hovering a message points at the building it is about
    $("log").addEventListener("mouseover", (e) => {
      const li = e.target.closest("li[data-building]");
      this.map.pointed = li ? Number(li.dataset.building) : null;
    });
    $("log").addEventListener("mouseleave", () => {
      this.map.pointed = null;
    });
    $("log").addEventListener("click", (e) => {
      const btn = e.target.closest("button[data-resend]");
      if (!btn) return;
      this.resend(JSON.parse(btn.dataset.resend));
    });
  }

  inquire(robot = $("cmd-robot").value) {
    return this.send({ kind: "inquire", robot });
  }

  instruct(robot = $("cmd-robot").value, building = Number($("cmd-building").value)) {
    if (!building) return null;
    return this.send({ kind: "instruct", robot, building });
  }

  resend({ robot, building }) {
    $("cmd-robot").value = robot;
    this.selectBuilding(building);
    return this.instruct(robot, building);
  }

  selectBuilding(id) {
    $("cmd-building").value = String(id);
    this.map.selected = id;
  }

  /** A sub-task (search, treat, shut_gas), unless it cannot apply: then say why. */
  act(kind) {
    if (!this.view) return null;
    const can = humanAbilities(this.view)[kind];
    if (!can.ok) {
      this.flash($("human-feedback"), can.why, "bad");
      return null;
    }
    return this.send({ kind });
  }

  move(target) {
    if (!this.view) return null;
    const can = humanAbilities(this.view).move(target);
    if (!can.ok) {
      this.flash($("human-feedback"), can.why, "bad");
      return null;
    }
    return this.send({ kind: "move", target });
  }

  onPick(target, e) {
    if (e.shiftKey && target !== SHELTER) {
      this.selectBuilding(target);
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
    if (target === SHELTER) canvas.title = "Shelter — click to walk there";
    else {
      const b = this.view.buildings.find((x) => x.id === target);
      let gas = "";
      const g = this.view.gas;
      if (g && g.building === target) {
        if (g.shut) gas = ", gas leak shut";
        else if (typeof g.density === "number") {
          const when = g.source === "shown" || typeof g.as_of !== "number" ? "" : ` as of ${clock(g.as_of)}`;
          gas = `, gas leak ${Math.round(100 * g.density)}%${when}`;
        } else gas = ", gas leak";
      }
      canvas.title = `Building ${target}: ${STATUS_LABEL[buildingStatus(b)]}${gas} — click to walk there, Shift+click to send ${$("cmd-robot").value}`;
    }
  }

  /** Build the selects and move buttons for this view's buildings and robots. */
  _setupControls() {
    const v = this.view;
    const robots = v.robots || ["R1", "R2"];
    const robotSel = $("cmd-robot");
    const currentRobot = robotSel.value;
    robotSel.replaceChildren(...robots.map((r) => new Option(r, r)));
    if (robots.includes(currentRobot)) robotSel.value = currentRobot;
    const bSel = $("cmd-building");
    const current = bSel.value;
    bSel.replaceChildren(...v.buildings.map((b) => new Option(`Building ${b.id}`, String(b.id))));
    if (current && v.buildings.some((b) => String(b.id) === current)) bSel.value = current;
    this.map.selected = Number(bSel.value);
    const moves = $("move-buttons");
    const buttons = [
      this._moveButton(SHELTER, "Shelter", "0"),
      ...v.buildings.map((b) => this._moveButton(b.id, `B${b.id}`, b.id <= 9 ? String(b.id) : "")),
    ];
    moves.replaceChildren(...buttons);
  }

  _moveButton(target, label, key) {
    const btn = document.createElement("button");
    btn.type = "button";
    btn.className = "btn btn-move";
    btn.dataset.target = String(target);
    // The name is the visible text and then, for screen readers, what it does and the state.
    btn.innerHTML = `<span class="sw-mini" aria-hidden="true"></span><span></span><span class="sr-only"></span>${key ? `<kbd aria-hidden="true">${key}</kbd>` : ""}`;
    if (key) btn.setAttribute("aria-keyshortcuts", key);
    btn.children[1].textContent = label;
    btn.children[2].textContent = ` — walk to ${placeName(target)}`;
    btn.addEventListener("click", () => this.move(target));
    return btn;
  }

  renderControls() {
    const v = this.view;
    const open = this.link.isOpen && !!v && !this.ended && !this.paused;
    const offline = !open;
    const why = this.ended ? "The trial has ended." : "Not connected.";
    const set = (btn, ok, reason) => {
      btn.disabled = !ok;
      btn.title = ok ? "" : reason;
    };
    set($("btn-status"), open, why);
    set($("btn-go"), open && !!$("cmd-building").value, why);
    if (!v) return;
    const can = humanAbilities(v);
    set($("btn-search"), !offline && can.search.ok, offline ? why : can.search.why);
    set($("btn-treat"), !offline && can.treat.ok, offline ? why : can.treat.why);
    set($("btn-shut"), !offline && can.shut_gas.ok, offline ? why : can.shut_gas.why);
    const h = v.human || {};
    for (const btn of $("move-buttons").children) {
      const target = btn.dataset.target === SHELTER ? SHELTER : Number(btn.dataset.target);
      const m = can.move(target);
      set(btn, !offline && m.ok, offline ? why : m.why);
      const here = h.action !== "moving" && h.location === target;
      const going = h.action === "moving" && h.target === target;
      btn.classList.toggle("is-here", here);
      btn.classList.toggle("is-going", going);
      btn.setAttribute("aria-current", here ? "location" : "false");
      const b = target === SHELTER ? null : v.buildings.find((x) => x.id === target);
      btn.dataset.status = b ? buildingStatus(b) : "shelter";
      const state = b ? `, ${STATUS_LABEL[btn.dataset.status].toLowerCase()}` : "";
      btn.children[2].textContent = ` — walk to ${placeName(target)}${state}`;
    }
  }

  // -- rendering ---------------------------------------------------------------------------
  render(full, patch = {}) {
    const v = this.view;
    if (full || "time_left" in patch || "time" in patch) this._timer();
    if (full || "human" in patch || "buildings" in patch || "gas" in patch || "outcome" in patch) {
      this._activity();
      this.renderControls();
      this._summary();
    }
    if (full || "messages" in patch) this._messages();
    if (full) this._linkView();
    this.root.dataset.tick = String(v.tick ?? "");
  }

  _timer() {
    const v = this.view;
    const left = v.time_left ?? Math.max(0, (v.time_limit || 300) - (v.time || 0));
    $("time-left").textContent = clock(left);
    $("time-bar").style.width = `${(100 * left) / (v.time_limit || 300)}%`;
    $("timer").dataset.urgent = left <= 30 ? "true" : "false";
  }

  _activity() {
    const h = this.view.human || {};
    $("activity-text").textContent = actionText(h);
    const bar = $("activity-bar");
    const active = typeof h.progress === "number" && h.action !== "idle";
    bar.parentElement.hidden = !active;
    bar.style.width = active ? `${Math.round(100 * h.progress)}%` : "0%";
    $("activity").dataset.action = h.action || "idle";
  }

  _summary() {
    const v = this.view;
    const parts = v.buildings.map((b) => {
      let s = `Building ${b.id}: ${STATUS_LABEL[buildingStatus(b)]}`;
      if (b.victims && b.victims.length) {
        const counts = {};
        for (const x of b.victims) counts[x.state] = (counts[x.state] || 0) + 1;
        s += ` (${Object.entries(counts).map(([k, n]) => `${n} ${k}`).join(", ")})`;
      }
      return s;
    });
    if (v.gas) {
      let d = typeof v.gas.density === "number" ? ` at ${Math.round(100 * v.gas.density)}%` : "";
      if (d && v.gas.source !== "shown" && typeof v.gas.as_of === "number") {
        d += ` (as of ${clock(v.gas.as_of)})`;
      }
      parts.push(v.gas.shut ? `Gas leak in Building ${v.gas.building} is shut` : `Gas leak in Building ${v.gas.building}${d}`);
    }
    const text = `${parts.join(". ")}. ${actionText(v.human)}.`;
    $("map").setAttribute("aria-label", `Map. ${text}`);
    const summary = $("map-summary");
    if (summary.textContent !== text) summary.textContent = text;
  }

  _messages() {
    const msgs = this.view.messages || [];
    const log = $("log");
    if (msgs.length < this.renderedMessages) {
      this.renderedMessages = 0;
      log.replaceChildren(...this.pendingCommands.values());
    }
    const firstPending = log.querySelector(".msg-pending");
    const stick = log.scrollHeight - log.scrollTop - log.clientHeight < 40;
    for (let i = this.renderedMessages; i < msgs.length; i += 1) {
      log.insertBefore(this._messageItem(msgs[i], i), firstPending);
    }
    const added = msgs.length > this.renderedMessages;
    this.renderedMessages = msgs.length;
    if (added && this.ended) this._resultWords();
    this._typing();
    this._logEmpty();
    if (added) this._scrollLog(stick);
  }

  _messageItem(m, index) {
    const li = document.createElement("li");
    const human = m.sender === HUMAN;
    li.className = `msg ${human ? "msg-human" : "msg-robot"} msg-${m.type}`;
    if (m.strategy) li.classList.add("msg-repair", `repair-${m.strategy}`);
    li.dataset.type = m.type;
    li.dataset.index = String(index);
    const about = messageBuilding(m);
    if (about !== null) li.dataset.building = String(about);
    const meta = document.createElement("div");
    meta.className = "msg-meta";
    const who = (name, cls) => {
      const s = document.createElement("span");
      s.className = `who ${cls}`;
      s.textContent = name;
      return s;
    };
    if (human) meta.append(who("You", "who-h"), " → ", who(m.receiver, "who-r"));
    else meta.append(who(m.sender, "who-r"));
    const time = document.createElement("time");
    time.textContent = clock(m.time);
    time.title = `${Number(m.time).toFixed(1)} s into the trial`;
    meta.append(" ", time);
    if (m.strategy) {
      const tag = document.createElement("span");
      tag.className = "tag";
      tag.textContent = REPAIR_LABEL[m.strategy] || m.strategy;
      meta.append(" ", tag);
    } else if (!human && (m.type === "refuse" || m.type === "comply")) {
      const tag = document.createElement("span");
      tag.className = `tag tag-${m.type}`;
      tag.textContent = m.type === "refuse" ? "Refused" : "Complies";
      meta.append(" ", tag);
    }
    const text = document.createElement("p");
    text.className = "msg-text";
    const conf = messageConfidence(m);
    // the confidence is drawn as a meter; drop the parenthesised repeat from the sentence
    text.textContent = conf === null ? m.text : m.text.replace(/\s*\(Confidence: \d+%\.\)$/, "");
    li.append(meta, text);
    if (conf !== null) {
      const c = document.createElement("div");
      c.className = "confidence";
      const pct = Math.round(100 * conf);
      c.innerHTML = `<span class="confidence-label">Confidence</span>
        <meter min="0" max="100" low="50" high="80" optimum="100" value="${pct}">${pct}%</meter>
        <span class="confidence-value">${pct}%</span>`;
      li.append(c);
    }
    const again = resendTarget(this.view, index);
    if (again) {
      const btn = document.createElement("button");
      btn.type = "button";
      btn.className = "btn btn-small btn-primary";
      btn.dataset.resend = JSON.stringify(again);
      btn.innerHTML = `Resend: ${again.robot} → Building ${again.building} <kbd aria-hidden="true">Y</kbd>`;
      btn.setAttribute("aria-keyshortcuts", "Y");
      li.append(btn);
      this.lastResend = { ...again, time: m.time };
    }
    return li;
  }

  /** "R1 is answering…" while a command to a robot has no reply yet (they reply after ~1 s). */
  _typing() {
    const log = $("log");
    for (const el of log.querySelectorAll(".typing")) el.remove();
    if (this.ended || !this.view) return;
    const last = {};
    for (const m of this.view.messages || []) {
      if (m.sender === HUMAN && (m.type === "inquire" || m.type === "instruct")) {
        last[m.receiver] = "asked";
      } else if (m.receiver === HUMAN) last[m.sender] = "answered";
    }
    for (const [robot, st] of Object.entries(last)) {
      if (st !== "asked") continue;
      const li = document.createElement("li");
      li.className = "typing";
      li.dataset.robot = robot;
      li.setAttribute("aria-hidden", "true");
      li.innerHTML = `<span class="who who-r"></span> <span class="dots"><i></i><i></i><i></i></span>`;
      li.firstChild.textContent = robot;
      log.append(li);
    }
  }

  _logEmpty() {
    $("log-empty").hidden = $("log").children.length > 0;
  }

  _scrollLog(stick) {
    const log = $("log");
    if (stick) log.scrollTop = log.scrollHeight;
  }

  // -- the end -----------------------------------------------------------------------------
  showResult(outcome, status = "ended") {
    if (this.ended) return;
    const v = this.view || {};
    outcome = outcome || { result: "failure", reason: status, time: v.time };
    this.ended = outcome;
    const success = outcome.result === "success" || outcome.success === true;
    $("result").hidden = false;
    $("result").dataset.result = success ? "success" : "failure";
    $("result").dataset.status = status || "ended";
    let title = success ? "Mission complete" : "Mission failed";
    if (status === "invalid" || status === "interrupted") title = "Trial stopped";
    $("result-title").textContent = title;
    $("result-reason").textContent = OUTCOME_REASON[outcome.reason] || outcome.reason || "";
    $("result-duration").textContent = `${clock(outcome.time ?? v.time)} (${Number(outcome.time ?? v.time ?? 0).toFixed(1)} s)`;
    const msgs = v.messages || [];
    const nInq = msgs.filter((m) => m.sender === HUMAN && m.type === "inquire").length;
    const nIns = msgs.filter((m) => m.sender === HUMAN && m.type === "instruct").length;
    const commands = outcome.commands ?? commandCount(v);
    $("result-commands").textContent = `${commands} (${nInq} Status?, ${nIns} Go!)`;
    const injured = (v.buildings || []).flatMap((b) => b.victims || []).filter((x) => x.state !== "uninjured");
    $("result-delivered").textContent = injured.length
      ? `${v.delivered ?? 0} of ${injured.length} found`
      : `${v.delivered ?? 0}`;
    const searched = (v.buildings || []).filter((b) => b.searched).length;
    $("result-searched").textContent = `${searched} of ${(v.buildings || []).length}`;
    const next = this.root.dataset.nextUrl;
    if (next) {
      $("result-next").href = next;
      $("result-next").textContent = "Continue";
    }
    this._resultWords();
    for (const el of this.root.children) if (el.id !== "result") el.inert = true; // modal
    // Keep listening a moment: the last tick's messages (an apology, say) may still come.
    this.link.finish(3000);
    this.renderControls();
    this._linkView();
    $("result").querySelector(".result").focus();
  }

  /** Robot messages sent at the outcome (apology, denial) go on the result screen too. */
  _resultWords() {
    if (!this.ended || !this.view) return;
    const at = this.ended.time ?? this.view.time;
    const words = (this.view.messages || []).filter(
      (m) => m.sender !== HUMAN && typeof at === "number" && m.time >= at - 1e-6,
    );
    const list = $("result-words-list");
    list.replaceChildren(
      ...words.map((m) => {
        const li = document.createElement("li");
        const who = document.createElement("strong");
        who.textContent = `${m.sender}: `;
        li.append(who, m.text);
        if (m.strategy) li.dataset.strategy = m.strategy;
        return li;
      }),
    );
    $("result-words").hidden = words.length === 0;
  }

  // -- keyboard ----------------------------------------------------------------------------
  _keys() {
    document.addEventListener("keydown", (e) => {
      if (e.ctrlKey || e.metaKey || e.altKey || this.ended) return;
      if (e.target instanceof HTMLInputElement || e.target instanceof HTMLTextAreaElement) return;
      const digit = /^Digit(\d)$/.exec(e.code) || /^Numpad(\d)$/.exec(e.code);
      const key = e.key.toLowerCase();
      let handled = true;
      if (digit) {
        const n = Number(digit[1]);
        if (e.shiftKey && n > 0) {
          if (this.view && this.view.buildings.some((b) => b.id === n)) {
            this.selectBuilding(n);
            this.instruct();
          }
        } else if (n === 0) this.move(SHELTER);
        else if (this.view && this.view.buildings.some((b) => b.id === n)) this.move(n);
      } else if (key === "s") this.act("search");
      else if (key === "t") this.act("treat");
      else if (key === "x") this.act("shut_gas");
      else if (key === "q" || e.key === "?") this.inquire();
      else if (key === "g") this.instruct();
      else if (key === "r") {
        const sel = $("cmd-robot");
        sel.selectedIndex = (sel.selectedIndex + 1) % sel.options.length;
        this.flash($("cmd-feedback"), `Robot ${sel.value} selected`, "info");
      } else if (key === "b") {
        const sel = $("cmd-building");
        sel.selectedIndex = (sel.selectedIndex + 1) % sel.options.length;
        this.selectBuilding(Number(sel.value));
      } else if (key === "y") {
        const last = this.lastResend;
        if (last) this.resend(last);
      } else handled = false;
      if (handled) e.preventDefault();
    });
  }
}
