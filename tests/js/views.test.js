// The console's pure readings of a full state (static/js/console/views.js), the trust plot's
// repair marks (plots.js) and the map's motion between ticks (map.js).
import "./server_values.js";
import assert from "node:assert/strict";
import { test } from "node:test";

const { experimenterView, gasTruthText } = await import("../../static/js/console/views.js");
const { repairTimes } = await import("../../static/js/console/plots.js");
const { Motion, circleHitsBox } = await import("../../static/js/map.js");

const state = {
  time: 42,
  buildings: [{ id: 1, searched: false, victims: null }, { id: 2, searched: false, victims: null }],
  victims: [{ id: 1, building: 1, state: "carried" }, { id: 2, building: 1, state: "uninjured" }],
  gas_truth: { building: 2, density: 0.4567, open: true, explosion_time: 210.4 },
  human_gas: null,
};

test("the experimenter sees every victim (carried as treated) and the gas leak as it is", () => {
  const v = experimenterView(state);
  assert.deepEqual(v.buildings, [
    { id: 1, searched: true, victims: [{ id: 1, state: "treated" }, { id: 2, state: "uninjured" }] },
    { id: 2, searched: true, victims: [] },
  ]);
  assert.deepEqual(v.gas, { building: 2, density: 0.4567, as_of: 42, shut: false, source: "shown" });
  assert.equal(state.buildings[0].searched, false); // the state itself is left alone
});

test("the gas truth in a sentence", () => {
  assert.equal(gasTruthText(state), "Gas leak: building 2, density 0.46, open; explosion at 210 s · the participant has not found it");
  assert.equal(gasTruthText({ ...state, human_gas: {} }).endsWith("the participant knows of it"), true);
  assert.equal(gasTruthText({}), "");
});

test("repair marks are the times of a robot's repair messages", () => {
  const log = [
    { sender: "R1", strategy: "apology", time: 3 },
    { sender: "R1", strategy: null, time: 4 },
    { sender: "R2", strategy: "denial", time: 5 },
  ];
  assert.deepEqual(repairTimes(log, "R1"), [3]);
});

test("motion interpolates between samples and never past the newest", () => {
  const m = new Motion();
  m.reset(0, { H: { x: 0, y: 0 } });
  m.add(1, { H: { x: 10, y: 20 } });
  assert.deepEqual(m.at(0.5), { H: { x: 5, y: 10 } });
  assert.deepEqual(m.at(-1), { H: { x: 0, y: 0 } });
  assert.deepEqual(m.at(7), { H: { x: 10, y: 20 } });
  m.add(1, { H: { x: 12, y: 20 } }); // the same time again: replaces
  assert.deepEqual(m.at(1), { H: { x: 12, y: 20 } });
  for (let t = 2; t < 40; t += 1) m.add(t, { H: { x: t, y: 0 } });
  assert.ok(m.samples.length <= 12);
});

test("a circle touches a box when their distance is under its radius", () => {
  const box = { x: 0, y: 0, w: 10, h: 10 };
  assert.equal(circleHitsBox(5, 5, 1, box), true);
  assert.equal(circleHitsBox(13, 5, 2, box), false);
  assert.equal(circleHitsBox(11, 5, 2, box), true);
});
