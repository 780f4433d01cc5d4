// The two panels' controls: the robot and building selects, Status? and Go!, the human's
// sub-task buttons and the walk buttons. Whether an action can apply, and why not, comes from
// the server's view (`view.actions`, the engine's own checks and words); the page adds only
// what the link says (not connected, paused, over).

import { _, said } from "./i18n.js";
import { SHELTER, STATUS_STATE, actionText, buildingStatus, clock, placeName } from "./labels.js";
import { $, byId } from "./dom.js";

/** @param {string} id */
const select = (id) => byId(id, HTMLSelectElement);
/** @param {string} id */
const button = (id) => byId(id, HTMLButtonElement);

const SUBTASK_BUTTON = { search: "btn-search", treat: "btn-treat", shut_gas: "btn-shut" };

/** The view's verdict on an action: {ok, reason}; `target` for a move. */
export function actionState(view, kind, target) {
  const actions = (view && view.actions) || {};
  const entry = kind === "move" ? (actions.move || []).find((m) => m.target === target) : actions[kind];
  return entry || { ok: false, reason: _("Not possible now.") };
}

export class Controls {
  /** `onInquire()`, `onInstruct()`, `onAct(kind)`, `onMove(target)`, `onSelect(building)`. */
  constructor({ onInquire, onInstruct, onAct, onMove, onSelect }) {
    this.onMove = onMove;
    this.onSelect = onSelect;
    $("btn-status").addEventListener("click", () => onInquire());
    $("btn-go").addEventListener("click", () => onInstruct());
    for (const [kind, id] of Object.entries(SUBTASK_BUTTON)) {
      $(id).addEventListener("click", () => onAct(kind));
    }
    select("cmd-building").addEventListener("change", () => onSelect(this.building));
  }

  get robot() {
    return select("cmd-robot").value;
  }

  get building() {
    return Number(select("cmd-building").value);
  }

  selectRobot(robot) {
    select("cmd-robot").value = robot;
  }

  selectBuilding(id) {
    select("cmd-building").value = String(id);
    this.onSelect(id);
  }

  /** The next robot / building in its select (keyboard R and B). */
  cycleRobot() {
    const sel = select("cmd-robot");
    sel.selectedIndex = (sel.selectedIndex + 1) % sel.options.length;
    return sel.value;
  }

  cycleBuilding() {
    const sel = select("cmd-building");
    sel.selectedIndex = (sel.selectedIndex + 1) % sel.options.length;
    this.selectBuilding(Number(sel.value));
  }

  /** Build the selects and walk buttons for this view's buildings and robots. */
  setup(view) {
    const robots = view.robots;
    const robotSel = select("cmd-robot");
    const currentRobot = robotSel.value;
    robotSel.replaceChildren(...robots.map((r) => new Option(r, r)));
    if (robots.includes(currentRobot)) robotSel.value = currentRobot;
    const bSel = select("cmd-building");
    const current = bSel.value;
    bSel.replaceChildren(...view.buildings.map((b) => new Option(_("Building {building}", { building: b.id }), String(b.id))));
    if (current && view.buildings.some((b) => String(b.id) === current)) bSel.value = current;
    this.onSelect(this.building);
    $("move-buttons").replaceChildren(
      this._moveButton(SHELTER, _("Shelter"), "0"),
      ...view.buildings.map((b) => this._moveButton(b.id, `B${b.id}`, b.id <= 9 ? String(b.id) : "")),
    );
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
    btn.children[2].textContent = _(" — walk to {place}", { place: placeName(target) });
    btn.addEventListener("click", () => this.onMove(target));
    return btn;
  }

  /** Enable what can apply now. `blocked`: why nothing can (not connected, over), or null. */
  render(view, blocked) {
    /** @type {(btn: HTMLButtonElement, ok: boolean, reason: string | null | undefined) => void} */
    const set = (btn, ok, reason) => {
      btn.disabled = !ok;
      btn.title = ok ? "" : said(reason) || "";
    };
    set(button("btn-status"), !blocked && actionState(view, "inquire").ok, blocked || actionState(view, "inquire").reason);
    const go = actionState(view, "instruct");
    set(button("btn-go"), !blocked && go.ok && !!select("cmd-building").value, blocked || go.reason);
    if (!view) return;
    for (const [kind, id] of Object.entries(SUBTASK_BUTTON)) {
      const can = actionState(view, kind);
      set(button(id), !blocked && can.ok, blocked || can.reason);
    }
    const h = view.human || {};
    for (const btn of $("move-buttons").querySelectorAll("button")) {
      const target = btn.dataset.target === SHELTER ? SHELTER : Number(btn.dataset.target);
      const can = actionState(view, "move", target);
      set(btn, !blocked && can.ok, blocked || can.reason);
      const here = h.action !== "moving" && h.location === target;
      const going = h.action === "moving" && h.target === target;
      btn.classList.toggle("is-here", here);
      btn.classList.toggle("is-going", going);
      btn.setAttribute("aria-current", here ? "location" : "false");
      const b = target === SHELTER ? null : view.buildings.find((x) => x.id === target);
      btn.dataset.status = b ? buildingStatus(b) : "shelter";
      const state = b ? `, ${STATUS_STATE[btn.dataset.status]}` : "";
      btn.children[2].textContent = _(" — walk to {place}", { place: placeName(target) }) + state;
    }
  }

  /** The timer, the human's activity and its progress bar. */
  renderTimer(view) {
    const left = view.time_left;
    $("time-left").textContent = clock(left);
    $("time-bar").style.width = `${(100 * left) / view.time_limit}%`;
    $("timer").dataset.urgent = left <= 30 ? "true" : "false";
  }

  renderActivity(view) {
    const h = view.human || {};
    $("activity-text").textContent = actionText(h);
    const bar = $("activity-bar");
    const active = typeof h.progress === "number" && h.action !== "idle";
    bar.parentElement.hidden = !active;
    bar.style.width = active ? `${Math.round(100 * h.progress)}%` : "0%";
    $("activity").dataset.action = h.action || "idle";
  }
}
