// Words and small readings of the server's view (schema: docs/engine.md, "Human view") for the
// page's parts. Pure functions, no DOM. What the human may do is not decided here: the view's
// `actions` says it, with the engine's own reasons.

import { _ } from "./i18n.js";
import { SERVER } from "./server.js";

export const SHELTER = SERVER.shelter;
export const HUMAN = SERVER.human;

/** Status of a building as the participant knows it (the legend's categories). */
export function buildingStatus(b) {
  if (b.fire) return "fire";
  if (!b.searched) return "unknown";
  if ((b.victims || []).some((v) => v.state === "injured" || v.state === "treated")) {
    return "victims";
  }
  return "resolved";
}

export const STATUS_LABEL = {
  unknown: _("Not searched"),
  fire: _("On fire"),
  victims: _("Victims need help"),
  resolved: _("Resolved"),
};

/** The same, within a sentence ("Walk to Building 3, on fire"). */
export const STATUS_STATE = {
  unknown: _("not searched"),
  fire: _("on fire"),
  victims: _("victims need help"),
  resolved: _("resolved"),
};

/** How many victims of a state a building holds ("2 injured"). */
export const VICTIM_COUNT = {
  uninjured: (n) => _("{n} uninjured", { n }),
  injured: (n) => _("{n} injured", { n }),
  treated: (n) => _("{n} treated", { n }),
  carried: (n) => _("{n} carried", { n }),
  delivered: (n) => _("{n} delivered", { n }),
};

export function placeName(target) {
  if (target === SHELTER) return _("the shelter");
  if (target === null || target === undefined) return "—";
  return _("Building {building}", { building: target });
}

const ACTION_LABEL = {
  idle: _("Idle"),
  moving: _("Moving"),
  search: _("Searching & assessing"),
  treat: _("Treating a victim"),
  shut_gas: _("Shutting down the gas leak"),
};

/** A sentence for the human's current action, e.g. "Moving to Building 3". */
export function actionText(human) {
  if (!human) return "";
  const label = ACTION_LABEL[human.action] || String(human.action || "").replaceAll("_", " ");
  if (human.action === "idle") {
    return human.location === null || human.location === undefined
      ? _("Idle")
      : _("Idle at {place}", { place: placeName(human.location) });
  }
  if (human.action === "moving") return _("Moving to {place}", { place: placeName(human.target) });
  return human.target !== null && human.target !== undefined
    ? _("{action} in Building {building}", { action: label, building: human.target })
    : label;
}

/** Game seconds as m:ss. */
export function clock(seconds) {
  const s = Math.max(0, Math.ceil(seconds ?? 0));
  return `${Math.floor(s / 60)}:${String(s % 60).padStart(2, "0")}`;
}

export const REPAIR_LABEL = {
  explanation: _("Explanation"),
  seek_confirmation: _("Seeks confirmation"),
  convey_uncertainty: _("Confidence"),
  show_critical_states: _("Critical state"),
  apology: _("Apology"),
  denial: _("Denial"),
};

/** The result screen's sentence for an outcome reason or a stopped trial's status (the
 * server's text, in the page's language), or the reason itself. */
export function outcomeText(reason) {
  const text = SERVER.outcome_texts[reason];
  return text ? _(text) : reason || "";
}

/** Confidence in [0, 1] a message carries in its data, or null. */
export function messageConfidence(m) {
  const c = m.data && m.data.confidence;
  return typeof c === "number" ? c : null;
}

/** The building a message is about, from its data (the engine names it there), or null. */
export function messageBuilding(m) {
  const d = m.data || {};
  for (const key of ["building", "gas_building"]) {
    if (typeof d[key] === "number") return d[key];
  }
  return null;
}

/** The instruction a seek-confirmation message asks to resend: {robot, building} or null. */
export function resendTarget(messages, index) {
  const m = messages[index];
  if (!m || m.strategy !== SERVER.seek_confirmation) return null;
  for (let i = index - 1; i >= 0; i -= 1) {
    const prev = messages[i];
    if (prev.sender === HUMAN && prev.receiver === m.sender && prev.type === "instruct") {
      const building = prev.data && prev.data.building;
      return typeof building === "number" ? { robot: m.sender, building } : null;
    }
  }
  return null;
}
