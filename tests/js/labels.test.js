// The pure readings of the view (static/js/labels.js) and an action's verdict (controls.js).
import { SERVER_VALUES } from "./server_values.js";
import assert from "node:assert/strict";
import { test } from "node:test";

const labels = await import("../../static/js/labels.js");
const { actionState } = await import("../../static/js/controls.js");

test("the shelter and the human are the server's names", () => {
  assert.equal(labels.SHELTER, SERVER_VALUES.shelter);
  assert.equal(labels.HUMAN, SERVER_VALUES.human);
});

test("a building's status as the participant knows it", () => {
  assert.equal(labels.buildingStatus({ fire: true, searched: true, victims: [] }), "fire");
  assert.equal(labels.buildingStatus({ fire: false, searched: false, victims: null }), "unknown");
  assert.equal(labels.buildingStatus({ fire: false, searched: true, victims: [{ id: 1, state: "injured" }] }), "victims");
  assert.equal(labels.buildingStatus({ fire: false, searched: true, victims: [{ id: 1, state: "treated" }] }), "victims");
  assert.equal(labels.buildingStatus({ fire: false, searched: true, victims: [{ id: 1, state: "delivered" }] }), "resolved");
  assert.equal(labels.buildingStatus({ fire: false, searched: true, victims: [] }), "resolved");
});

test("places, actions and the clock in words", () => {
  assert.equal(labels.placeName(labels.SHELTER), "the shelter");
  assert.equal(labels.placeName(3), "Building 3");
  assert.equal(labels.placeName(null), "—");
  assert.equal(labels.actionText({ action: "idle", location: 2 }), "Idle at Building 2");
  assert.equal(labels.actionText({ action: "idle", location: null }), "Idle");
  assert.equal(labels.actionText({ action: "moving", target: labels.SHELTER }), "Moving to the shelter");
  assert.equal(labels.actionText({ action: "search", target: 4 }), "Searching & assessing in Building 4");
  assert.equal(labels.actionText({ action: "some_new_thing", target: null }), "some new thing");
  assert.equal(labels.clock(0), "0:00");
  assert.equal(labels.clock(59.2), "1:00"); // rounds up: the time left is never shown as less
  assert.equal(labels.clock(61), "1:01");
  assert.equal(labels.clock(-5), "0:00");
  assert.equal(labels.clock(undefined), "0:00");
});

test("every outcome and stopped status has the server's sentence; an unknown reason shows as it is", () => {
  for (const [reason, text] of Object.entries(SERVER_VALUES.outcome_texts)) {
    assert.equal(labels.outcomeText(reason), text);
  }
  assert.ok(labels.outcomeText("abandoned").length > 0);
  assert.equal(labels.outcomeText("not_a_reason"), "not_a_reason");
  assert.equal(labels.outcomeText(undefined), "");
});

test("a message's confidence and building come from its data", () => {
  assert.equal(labels.messageConfidence({ data: { confidence: 0.75 } }), 0.75);
  assert.equal(labels.messageConfidence({ data: {} }), null);
  assert.equal(labels.messageBuilding({ data: { building: 4 } }), 4);
  assert.equal(labels.messageBuilding({ data: { gas_building: 2 } }), 2);
  assert.equal(labels.messageBuilding({ data: { building: "4" } }), null);
});

test("a seek-confirmation message resends the human's last instruction to that robot", () => {
  const H = labels.HUMAN;
  const seek = SERVER_VALUES.seek_confirmation;
  const messages = [
    { sender: H, receiver: "R1", type: "instruct", data: { building: 3 } },
    { sender: H, receiver: "R2", type: "instruct", data: { building: 5 } },
    { sender: "R2", receiver: H, type: "comply", strategy: null, data: {} },
    { sender: "R1", receiver: H, type: "refuse", strategy: seek, data: {} },
  ];
  assert.deepEqual(labels.resendTarget(messages, 3), { robot: "R1", building: 3 });
  assert.equal(labels.resendTarget(messages, 2), null); // not a seek-confirmation
  assert.equal(labels.resendTarget([messages[3]], 0), null); // no instruction before it
});

test("an action's verdict is the view's, and 'not possible' without one", () => {
  const view = {
    actions: {
      search: { ok: false, reason: "Building 3 has already been searched." },
      move: [{ target: labels.SHELTER, ok: true, reason: null }, { target: 2, ok: false, reason: "busy" }],
    },
  };
  assert.deepEqual(actionState(view, "search"), view.actions.search);
  assert.deepEqual(actionState(view, "move", labels.SHELTER), { target: labels.SHELTER, ok: true, reason: null });
  assert.equal(actionState(view, "move", 2).reason, "busy");
  assert.equal(actionState(view, "move", 9).ok, false);
  assert.equal(actionState(null, "treat").ok, false);
});
