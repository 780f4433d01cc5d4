// What the experimenter sees of a game's full state (the server's `full_state`): the map with
// everything (the gas leak the participant has not found, every victim), and the gas truth in
// words, and a logged message as a line of the log. Shared by the live trial view and the
// replay viewer.

/** The human view with what the experimenter may see: the leak, every victim. */
export function experimenterView(state) {
  const view = { ...state };
  const truth = state.gas_truth;
  if (truth) {
    view.gas = { building: truth.building, density: truth.density, as_of: state.time,
                 shut: !truth.open, source: "shown" };
  }
  if (state.victims) {
    const byBuilding = new Map();
    for (const v of state.victims) {
      if (!byBuilding.has(v.building)) byBuilding.set(v.building, []);
      byBuilding.get(v.building).push({ id: v.id, state: v.state === "carried" ? "treated" : v.state });
    }
    view.buildings = state.buildings.map((b) => ({ ...b, searched: true, victims: byBuilding.get(b.id) || [] }));
  }
  return view;
}

/** The gas leak as only the experimenter knows it, in a sentence ("" without the truth). */
export function gasTruthText(state) {
  const truth = state.gas_truth;
  if (!truth) return "";
  return `Gas leak: building ${truth.building}, density ${truth.density.toFixed(2)}, ` +
    `${truth.open ? "open" : "shut"}; explosion at ${truth.explosion_time.toFixed(0)} s` +
    (state.human_gas ? " · the participant knows of it" : " · the participant has not found it");
}

/** A logged message as one line of the console's message log. */
export function messageLine(m) {
  const line = document.createElement("div");
  line.textContent = `${m.time.toFixed(1)} s  ${m.sender} → ${m.receiver} (${m.type})${m.text ? ": " + m.text : ""}` +
    (m.strategy ? `  [repair: ${m.strategy}]` : "");
  if (m.strategy) line.className = "repair";
  return line;
}
