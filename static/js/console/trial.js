// Watching one trial live: the experimenter's map (the participant client's MapView fed the
// full state, the hidden gas leak shown), the message log and the trust plots, updated from
// the server's event stream (twice a second; trust windows as they close). The plots and the
// log are drawn at once from the rows the page was rendered with, then replaced by the
// stream's first (full) update.

import { MapView } from "/static/js/map.js";
import { SERVER } from "/static/js/server.js";
import { TrustPlot, repairTimes } from "/static/js/console/plots.js";
import { experimenterView, gasTruthText, messageLine } from "/static/js/console/views.js";

const root = /** @type {HTMLElement} */ (document.querySelector("[data-trial]"));
const token = root.dataset.trial;
const log = document.querySelector("[data-messages]");
const statusPill = document.querySelector("[data-trial-status]");
const timeText = document.querySelector("[data-trial-time]");
const connectedText = document.querySelector("[data-trial-connected]");
const outcomeText = document.querySelector("[data-trial-outcome]");
const gasText = document.querySelector("[data-gas-truth]");
const windowCount = document.querySelector("[data-window-count]");

let map = null;
try {
  map = new MapView(document.querySelector("[data-map]"));
} catch (err) {
  console.error("map unavailable", err); // the plots and the log still work
}
const plots = {};
let windowsSeen = 0;

function addMessages(messages) {
  for (const m of messages) log.appendChild(messageLine(m));
  if (messages.length) log.scrollTop = log.scrollHeight;
}

function showLive(live, status) {
  statusPill.textContent = live ? live.status : status;
  connectedText.textContent = live ? `${live.connected} participant connection(s)` : "no live room";
  if (live && live.state && map) {
    const state = live.state;
    map.setState(experimenterView(state), { time: state.time, timeScale: 1, tickRate: state.tick_rate });
    if (state.gas_truth) gasText.textContent = gasTruthText(state);
    timeText.textContent = state.time.toFixed(1);
  }
}

function showOutcome(outcome) {
  if (outcome) {
    outcomeText.textContent = `Outcome: ${outcome.success ? "success" : "failure"} (${outcome.reason}) at ` +
      `${outcome.time.toFixed(1)} s, ${outcome.commands} commands`;
  }
}

function count(n) {
  windowsSeen += n;
  windowCount.textContent = `${windowsSeen} trust windows closed`;
  document.body.dataset.windows = String(windowsSeen);
}

/** Everything the view shows, from a full record (the page's rows or the stream's first update). */
function showAll(u) {
  for (const robot of SERVER.robots) {
    if (!plots[robot]) {
      const box = document.querySelector(`[data-plot="${robot}"]`);
      plots[robot] = new TrustPlot(box, robot, { width: Math.min(620, box.clientWidth || 560), timeLimit: u.time_limit });
    }
    plots[robot].set({ windows: u.windows, autonomy: u.autonomy, repairs: repairTimes(u.messages, robot) });
  }
  log.replaceChildren();
  addMessages(u.messages);
  windowsSeen = 0;
  count(u.windows.length);
}

showAll(JSON.parse(/** @type {HTMLElement} */ (document.querySelector("[data-trial-initial]")).dataset.trialInitial || "null"));

const source = new EventSource(`/console/api/trials/${encodeURIComponent(token)}/events`);
source.onmessage = (event) => {
  const u = JSON.parse(event.data);
  if (u.full) {
    showAll(u);
  } else {
    for (const robot of SERVER.robots) {
      plots[robot].set({ autonomy: u.autonomy });
      plots[robot].addWindows(u.windows);
      plots[robot].addRepairs(repairTimes(u.messages, robot));
    }
    addMessages(u.messages);
    count(u.windows.length);
  }
  showLive(u.live, u.status);
  showOutcome(u.outcome);
};
