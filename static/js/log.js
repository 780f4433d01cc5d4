// The message log: every message of the view, commands still being sent, "R1 is answering…",
// the confidence a report carries and the resend button of a seek-confirmation repair.

import { _ } from "./i18n.js";
import {
  HUMAN,
  REPAIR_LABEL,
  clock,
  messageBuilding,
  messageConfidence,
  resendTarget,
} from "./labels.js";

const $ = (id) => document.getElementById(id);

export class MessageLog {
  /** `onResend({robot, building})`; `onPoint(building|null)` while a message is hovered. */
  constructor({ onResend, onPoint }) {
    this.el = $("log");
    this.rendered = 0;
    this.pending = new Map(); // seq -> <li> of a command not yet acknowledged
    this.lastResend = null;
    this.el.addEventListener("mouseover", (e) => {
      const li = /** @type {HTMLElement | null} */ (/** @type {Element} */ (e.target).closest("li[data-building]"));
      onPoint(li ? Number(li.dataset.building) : null);
    });
    this.el.addEventListener("mouseleave", () => onPoint(null));
    this.el.addEventListener("click", (e) => {
      const btn = /** @type {HTMLElement | null} */ (/** @type {Element} */ (e.target).closest("button[data-resend]"));
      if (btn) onResend(JSON.parse(btn.dataset.resend));
    });
  }

  /** A fresh state: drop what was rendered, keep the commands still on their way. */
  reset() {
    this.rendered = 0;
    this.el.replaceChildren(...this.pending.values());
  }

  /** Append the view's new messages; returns whether any were added. */
  render(view, { ended, commands }) {
    const msgs = view.messages || [];
    if (msgs.length < this.rendered) this.reset();
    const firstPending = this.el.querySelector(".msg-pending");
    const stick = this.el.scrollHeight - this.el.scrollTop - this.el.clientHeight < 40;
    for (let i = this.rendered; i < msgs.length; i += 1) {
      this.el.insertBefore(this._item(msgs, i), firstPending);
    }
    const added = msgs.length > this.rendered;
    this.rendered = msgs.length;
    this._typing(msgs, ended, commands);
    this._empty();
    if (added) this._scroll(stick);
    return added;
  }

  /** A command sent and not yet acknowledged, shown greyed at the end of the log. */
  pendingCommand(entry, text) {
    if (this.pending.has(entry.seq)) return;
    const li = document.createElement("li");
    li.className = "msg msg-human msg-pending";
    li.innerHTML = `<div class="msg-meta"><span class="who who-h">You</span> → <span class="who who-r"></span>
      <span class="sending">sending…</span></div><p class="msg-text"></p>`;
    li.querySelector(".who-r").textContent = entry.input.robot;
    li.querySelector(".msg-text").textContent = text;
    this.el.append(li);
    this.pending.set(entry.seq, li);
    this._empty();
    this._scroll(true);
  }

  settle(seq) {
    if (!this.pending.has(seq)) return;
    this.pending.get(seq).remove();
    this.pending.delete(seq);
    this._empty();
  }

  _item(msgs, index) {
    const m = msgs[index];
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
    if (human) meta.append(who(_("You"), "who-h"), " → ", who(m.receiver, "who-r"));
    else meta.append(who(m.sender, "who-r"));
    const time = document.createElement("time");
    time.textContent = clock(m.time);
    time.title = _("{seconds} s into the trial", { seconds: Number(m.time).toFixed(1) });
    meta.append(" ", time);
    if (m.strategy) {
      const tag = document.createElement("span");
      tag.className = "tag";
      tag.textContent = REPAIR_LABEL[m.strategy] || m.strategy;
      meta.append(" ", tag);
    } else if (!human && (m.type === "refuse" || m.type === "comply")) {
      const tag = document.createElement("span");
      tag.className = `tag tag-${m.type}`;
      tag.textContent = m.type === "refuse" ? _("Refused") : _("Complies");
      meta.append(" ", tag);
    }
    const text = document.createElement("p");
    text.className = "msg-text";
    text.textContent = m.text;
    li.append(meta, text);
    const conf = messageConfidence(m);
    if (conf !== null) {
      const c = document.createElement("div");
      c.className = "confidence";
      const pct = Math.round(100 * conf);
      c.innerHTML = `<span class="confidence-label"></span>
        <meter min="0" max="100" low="50" high="80" optimum="100" value="${pct}">${pct}%</meter>
        <span class="confidence-value">${pct}%</span>`;
      c.firstChild.textContent = _("Confidence");
      li.append(c);
    }
    const again = resendTarget(msgs, index);
    if (again) {
      const btn = document.createElement("button");
      btn.type = "button";
      btn.className = "btn btn-small btn-primary";
      btn.dataset.resend = JSON.stringify(again);
      btn.innerHTML = `<span></span> <kbd aria-hidden="true">Y</kbd>`;
      btn.firstChild.textContent = _("Resend: {robot} → Building {building}", again);
      btn.setAttribute("aria-keyshortcuts", "Y");
      li.append(btn);
      this.lastResend = { ...again, time: m.time };
    }
    return li;
  }

  /** "R1 is answering…" while a command to a robot has no reply yet (they reply after ~1 s). */
  _typing(msgs, ended, commands) {
    for (const el of this.el.querySelectorAll(".typing")) el.remove();
    if (ended) return;
    const last = {};
    for (const m of msgs) {
      if (m.sender === HUMAN && commands.includes(m.type)) last[m.receiver] = "asked";
      else if (m.receiver === HUMAN) last[m.sender] = "answered";
    }
    for (const [robot, st] of Object.entries(last)) {
      if (st !== "asked") continue;
      const li = document.createElement("li");
      li.className = "typing";
      li.dataset.robot = robot;
      li.setAttribute("aria-hidden", "true");
      li.innerHTML = `<span class="who who-r"></span> <span class="dots"><i></i><i></i><i></i></span>`;
      li.firstChild.textContent = robot;
      this.el.append(li);
    }
  }

  _empty() {
    $("log-empty").hidden = this.el.children.length > 0;
  }

  _scroll(stick) {
    if (stick) this.el.scrollTop = this.el.scrollHeight;
  }
}
