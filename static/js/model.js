// What the page derives from the engine's `human_view()` dict (schema: docs/engine.md,
// "Human view"). Pure functions, no DOM: the map, the panels and the tests share them.

export const SHELTER = "shelter";
export const HUMAN = "H";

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
  unknown: "Not searched",
  fire: "On fire",
  victims: "Victims need help",
  resolved: "Resolved",
};

export function placeName(target) {
  if (target === SHELTER) return "the shelter";
  if (target === null || target === undefined) return "—";
  return `Building ${target}`;
}

const ACTION_LABEL = {
  idle: "Idle",
  moving: "Moving",
  search: "Searching & assessing",
  treat: "Treating a victim",
  shut_gas: "Shutting down the gas leak",
};

/** A sentence for the human's current action, e.g. "Moving to Building 3". */
export function actionText(human) {
  if (!human) return "";
  const label = ACTION_LABEL[human.action] || String(human.action || "").replaceAll("_", " ");
  if (human.action === "idle") {
    return human.location === null || human.location === undefined
      ? "Idle"
      : `Idle at ${placeName(human.location)}`;
  }
  if (human.action === "moving") return `Moving to ${placeName(human.target)}`;
  return human.target !== null && human.target !== undefined
    ? `${label} in Building ${human.target}`
    : label;
}

export function buildingById(view, id) {
  return (view.buildings || []).find((b) => b.id === id) || null;
}

/**
 * Which human actions can apply now, each {ok, why}: `why` says why not (tooltips).
 * Mirrors the engine's own checks, so a disabled button is one the engine would reject.
 */
export function humanAbilities(view) {
  const h = view.human || {};
  const busy = h.action && h.action !== "idle" && h.action !== "moving";
  const at = typeof h.location === "number" ? h.location : null;
  const b = at !== null ? buildingById(view, at) : null;
  const ended = !!view.outcome;
  const no = (why) => ({ ok: false, why });
  const yes = { ok: true, why: "" };
  const base = () => {
    if (ended) return no("The trial has ended.");
    if (busy) return no(`You are busy (${actionText(h).toLowerCase()}).`);
    if (!b) {
      return no(
        h.action === "moving"
          ? "You must be at a building (you are on the way)."
          : "You must be at a building (you are at the shelter).",
      );
    }
    if (b.fire) return no(`The entrance of Building ${b.id} is blocked by fire.`);
    return null;
  };
  const search = base() || (b.searched ? no(`Building ${b.id} has already been searched.`) : yes);
  let treat = base();
  if (!treat) {
    if (!b.searched) treat = no(`Building ${b.id} has not been searched yet.`);
    else if (!(b.victims || []).some((v) => v.state === "injured")) {
      treat = no(`There is no injured victim to treat in Building ${b.id}.`);
    } else treat = yes;
  }
  let shutGas = base();
  if (!shutGas) {
    const gas = view.gas;
    if (!gas || gas.building !== b.id) shutGas = no(`You know of no gas leak in Building ${b.id}.`);
    else if (gas.shut) shutGas = no("The gas leak is already shut down.");
    else shutGas = yes;
  }
  const move = (target) => {
    if (ended) return no("The trial has ended.");
    if (busy) return no(`You are busy (${actionText(h).toLowerCase()}).`);
    if (h.action !== "moving" && h.location === target) {
      return no(`You are already at ${placeName(target)}.`);
    }
    if (h.action === "moving" && h.target === target) {
      return no(`You are already on your way to ${placeName(target)}.`);
    }
    return yes;
  };
  return { search, treat, shut_gas: shutGas, move, busy, at };
}

/** Game seconds as m:ss. */
export function clock(seconds) {
  const s = Math.max(0, Math.ceil(seconds ?? 0));
  return `${Math.floor(s / 60)}:${String(s % 60).padStart(2, "0")}`;
}

/** Number of commands the human sent (inquire + instruct), from the message log. */
export function commandCount(view) {
  return (view.messages || []).filter(
    (m) => m.sender === HUMAN && (m.type === "inquire" || m.type === "instruct"),
  ).length;
}

export const REPAIR_LABEL = {
  explanation: "Explanation",
  seek_confirmation: "Seeks confirmation",
  convey_uncertainty: "Confidence",
  show_critical_states: "Critical state",
  apology: "Apology",
  denial: "Denial",
};

export const OUTCOME_REASON = {
  completed: "Every building was searched, every injured victim is in the shelter and the gas leak is shut down.",
  explosion: "The gas leak exploded before it was shut down.",
  time_limit: "Time ran out before the mission was complete.",
  invalid: "The trial was stopped because the connection was lost for too long.",
  interrupted: "The trial was interrupted by a server restart.",
};

/** Confidence in [0, 1] a message carries, or null. */
export function messageConfidence(m) {
  const c = m.data && m.data.confidence;
  return typeof c === "number" ? c : null;
}

/** The instruction a seek-confirmation message asks to resend: {robot, building} or null. */
export function resendTarget(view, index) {
  const m = view.messages[index];
  if (!m || m.strategy !== "seek_confirmation") return null;
  for (let i = index - 1; i >= 0; i -= 1) {
    const prev = view.messages[i];
    if (prev.sender === HUMAN && prev.receiver === m.sender && prev.type === "instruct") {
      const building = prev.data && prev.data.building;
      if (typeof building === "number") return { robot: m.sender, building };
      const match = /Building (\d+)/.exec(prev.text || "");
      return match ? { robot: m.sender, building: Number(match[1]) } : null;
    }
  }
  return null;
}

/** The building a message is about (its data, else the first "Building N" in its text). */
export function messageBuilding(m) {
  const d = m.data || {};
  for (const key of ["building", "gas_building"]) {
    if (typeof d[key] === "number") return d[key];
  }
  const match = /Building (\d+)/.exec(m.text || "");
  return match ? Number(match[1]) : null;
}
