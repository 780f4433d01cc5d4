// The result screen: outcome, duration, commands sent, victims and buildings, and the robots'
// last words (an apology or denial sent at the outcome).

import { _ } from "./i18n.js";
import { HUMAN, clock, outcomeText } from "./labels.js";
import { SERVER } from "./server.js";
import { $, byId, query } from "./dom.js";


export class ResultScreen {
  constructor(root) {
    this.root = root;
    this.outcome = null; // once shown
  }

  get shown() {
    return this.outcome !== null;
  }

  /** Show the result of `view` (`outcome` null: the trial stopped, `status` says how). */
  show(view, outcome, status, commands) {
    const v = view || {};
    outcome = outcome || { result: "failure", reason: status, time: v.time };
    this.outcome = outcome;
    const success = outcome.result === "success" || outcome.success === true;
    const box = $("result");
    box.hidden = false;
    box.dataset.result = success ? "success" : "failure";
    box.dataset.status = status || SERVER.ended_status;
    let title = success ? _("Mission complete") : _("Mission failed");
    if (SERVER.stopped_statuses.includes(status)) title = _("Trial stopped");
    $("result-title").textContent = title;
    $("result-reason").textContent = outcomeText(outcome.reason);
    const time = outcome.time ?? v.time;
    $("result-duration").textContent = `${clock(time)} (${Number(time ?? 0).toFixed(1)} s)`;
    const msgs = v.messages || [];
    const sent = (type) => msgs.filter((m) => m.sender === HUMAN && m.type === type).length;
    // per command type the server names (fields of the sentence: {inquire}, {instruct})
    const counts = Object.fromEntries(commands.map((type) => [type, sent(type)]));
    const total = Object.values(counts).reduce((n, k) => n + k, 0);
    $("result-commands").textContent = _("{total} ({inquire} Status?, {instruct} Go!)", { total, ...counts });
    const injured = (v.buildings || []).flatMap((b) => b.victims || []).filter((x) => x.state !== "uninjured");
    $("result-delivered").textContent = injured.length
      ? _("{delivered} of {found} found", { delivered: v.delivered ?? 0, found: injured.length })
      : `${v.delivered ?? 0}`;
    const searched = (v.buildings || []).filter((b) => b.searched).length;
    $("result-searched").textContent = _("{searched} of {buildings}", { searched, buildings: (v.buildings || []).length });
    const next = this.root.dataset.nextUrl;
    if (next) {
      const link = byId("result-next", HTMLAnchorElement);
      link.href = next;
      link.textContent = _("Continue");
    }
    this.words(v);
    for (const el of this.root.children) if (el.id !== "result") el.inert = true; // modal
    query(box, ".result", HTMLElement).focus();
  }

  /** Robot messages sent at the outcome (apology, denial) go on the result screen too. */
  words(view) {
    if (!this.outcome || !view) return;
    const at = this.outcome.time ?? view.time;
    const words = (view.messages || []).filter(
      (m) => m.sender !== HUMAN && typeof at === "number" && m.time >= at - 1e-6,
    );
    $("result-words-list").replaceChildren(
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
}
