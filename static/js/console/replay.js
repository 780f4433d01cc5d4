// The replay viewer: a game replayed by the server from its seed and logged inputs, every tick
// checked against its log, drawn here with the participant client's own MapView. The server
// sends the frames (a full state, then patch operations tick by tick, and each tick's digest),
// so nothing here applies a game rule: it only rebuilds states, draws them and follows the
// cursor with the messages and the trust plots.

import { MapView } from "/static/js/map.js";
import { SERVER } from "/static/js/server.js";
import { TrustPlot } from "/static/js/console/plots.js";
import { experimenterView, gasTruthText, messageLine } from "/static/js/console/views.js";

const SPEEDS = [1, 2, 4, 8, 16];
const FIRST_PIECE = 100; // ticks of the first answer: drawn at once, the rest follows
const PIECE = 1000; // ticks of each later answer
const PLOT_PERIOD = 100; // ms between cursor updates of the plots while playing

const root = /** @type {HTMLElement} */ (document.querySelector("[data-replay]"));
const token = root.dataset.replay;
const $ = (sel) => document.querySelector(sel);
const checkText = $("[data-replay-check]");
const playButton = $("[data-play]");
const speedSelect = $("[data-speed]");
const scrubber = $("[data-scrubber]");
const timeOut = $("[data-replay-time]");
const tickOut = $("[data-replay-tick]");
const lastText = $("[data-replay-last]");
const log = $("[data-messages]");
const gasText = $("[data-gas-truth]");
const mapTitle = $("[data-map-title]");
const jumpButtons = [.../** @type {NodeListOf<HTMLButtonElement>} */ (document.querySelectorAll("[data-jump]"))];
const stepButtons = [.../** @type {NodeListOf<HTMLButtonElement>} */ (document.querySelectorAll("[data-step]"))];
const viewRadios = [.../** @type {NodeListOf<HTMLInputElement>} */ (document.querySelectorAll("input[name=replay-view]"))];

/** ``state`` with the server's patch operations applied; unchanged parts are shared. */
export function applyOps(state, ops) {
  for (const [op, path, value] of ops) {
    if (!path.length) {
      state = op === "s" ? value : state.concat(value);
      continue;
    }
    state = copy(state);
    let parent = state;
    for (const key of path.slice(0, -1)) {
      parent[key] = copy(parent[key]);
      parent = parent[key];
    }
    const last = path[path.length - 1];
    parent[last] = op === "s" ? value : parent[last].concat(value);
  }
  return state;
}

function copy(value) {
  return Array.isArray(value) ? value.slice() : { ...value };
}

/** Every tick's state, rebuilt once from the initial state and the patches, on demand; the
 * pieces of the replay are added as they arrive (`last`: the last tick loaded). */
class Frames {
  constructor(data) {
    this.states = [data.initial];
    this.patches = data.patches.slice();
    this.digests = data.digests.slice();
    this.last = data.to;
  }

  extend(piece) {
    if (piece.from !== this.last) throw new Error(`replay piece from tick ${piece.from}, expected ${this.last}`);
    for (const p of piece.patches) this.patches.push(p);
    for (const d of piece.digests) this.digests.push(d);
    this.last = piece.to;
  }

  at(k) {
    while (this.states.length <= k) {
      const n = this.states.length;
      this.states.push(applyOps(this.states[n - 1], this.patches[n - 1]));
    }
    return this.states[k];
  }
}

/** The number of items of `sorted` (by .tick) at or before tick `k`. */
function countUpTo(sorted, k) {
  let lo = 0;
  let hi = sorted.length;
  while (lo < hi) {
    const mid = (lo + hi) >> 1;
    if (sorted[mid].tick <= k) lo = mid + 1;
    else hi = mid;
  }
  return lo;
}

const byTick = (a, b) => a.tick - b.tick;

class Player {
  constructor(data) {
    this.data = data;
    this.frames = new Frames(data);
    this.tickRate = data.tick_rate;
    this.lastTick = data.last_tick; // where the replay ends (loaded or not yet)
    this.k = 0;
    this.playing = false;
    this.speed = 1;
    this.full = false;
    this.anchor = null;
    this.plotAt = 0;
    this.messages = [...data.trial.messages].sort(byTick);
    this.windows = [...data.trial.windows].sort(byTick);
    this.autonomy = [...data.trial.autonomy].sort(byTick);
    this.repairs = this.messages.filter((m) => m.strategy);
    this.shownMessages = 0;
    this.shownWindows = -1;
    this.shownAutonomy = -1;
    this.map = null;
    try {
      this.map = new MapView($("[data-map]"));
    } catch (err) {
      console.error("map unavailable", err); // the log and the plots still work
    }
    this.plots = {};
    for (const robot of data.initial.robots || SERVER.robots) {
      const box = document.querySelector(`[data-plot="${robot}"]`);
      if (!box) continue;
      this.plots[robot] = new TrustPlot(box, robot, {
        width: Math.min(620, box.clientWidth || 560),
        timeLimit: data.initial.time_limit,
      });
    }
    this._frame = this._frame.bind(this);
  }

  get state() {
    return this.frames.at(this.k);
  }

  get view() {
    return this.full ? experimenterView(this.state) : this.state;
  }

  show(k, { plots = true } = {}) {
    this.k = Math.max(0, Math.min(this.frames.last, k));
    const state = this.state;
    if (this.map) this.map.setState(this.view, { time: state.time, timeScale: 1, tickRate: this.tickRate });
    root.dataset.tick = String(this.k);
    root.dataset.digest = this.frames.digests[this.k];
    root.dataset.view = this.full ? "full" : "participant";
    scrubber.value = String(this.k);
    const words = `${state.time.toFixed(1)} s, tick ${this.k} of ${this.lastTick}`;
    scrubber.setAttribute("aria-valuetext", words);
    timeOut.textContent = `${state.time.toFixed(1)} s`;
    tickOut.textContent = String(this.k);
    gasText.textContent = this.full ? gasTruthText(state) : "";
    this._messages();
    if (plots || performance.now() - this.plotAt > PLOT_PERIOD) this._plots(state.time);
    this._jumps();
  }

  _messages() {
    const n = countUpTo(this.messages, this.k);
    if (n === this.shownMessages) return;
    if (n < this.shownMessages) {
      while (log.children.length > n) log.lastChild.remove();
    } else {
      for (const m of this.messages.slice(this.shownMessages, n)) log.appendChild(messageLine(m));
      log.scrollTop = log.scrollHeight;
    }
    this.shownMessages = n;
    root.dataset.shownMessages = String(n);
  }

  _plots(time) {
    this.plotAt = performance.now();
    const nw = countUpTo(this.windows, this.k);
    const na = countUpTo(this.autonomy, this.k);
    if (nw !== this.shownWindows || na !== this.shownAutonomy) {
      const windows = this.windows.slice(0, nw);
      const autonomy = this.autonomy.slice(0, na);
      const repairs = this.repairs.slice(0, countUpTo(this.repairs, this.k));
      for (const [robot, plot] of Object.entries(this.plots)) {
        const times = repairs.filter((m) => m.sender === robot).map((m) => m.time);
        plot.set({ windows, autonomy, repairs: times });
      }
      this.shownWindows = nw;
      this.shownAutonomy = na;
      root.dataset.shownWindows = String(nw);
    }
    for (const plot of Object.values(this.plots)) plot.setCursor(time);
  }

  _jumps() {
    for (const button of jumpButtons) {
      const ticks = this.data.marks[button.dataset.jump] || [];
      const next = ticks.find((t) => t > this.k);
      button.disabled = next === undefined;
      const what = button.textContent.replace(/^Next /, "");
      button.title = next === undefined ? `no ${what} after this` : `${what} at tick ${next}`;
    }
    for (const button of stepButtons) {
      const d = Number(button.dataset.step);
      button.disabled = (d < 0 && this.k === 0) || (d > 0 && this.k === this.frames.last);
    }
  }

  jump(kind, direction = 1) {
    const ticks = this.data.marks[kind] || [];
    const target = direction > 0 ? ticks.find((t) => t > this.k) : [...ticks].reverse().find((t) => t < this.k);
    if (target !== undefined) this.seek(target);
  }

  seek(k) {
    this.show(k);
    if (this.playing) this.anchor = { wall: performance.now(), tick: this.k };
  }

  setSpeed(speed) {
    this.speed = speed;
    speedSelect.value = String(speed);
    if (this.playing) this.anchor = { wall: performance.now(), tick: this.k };
  }

  setFull(full) {
    this.full = full;
    for (const r of viewRadios) r.checked = (r.value === "full") === full;
    mapTitle.textContent = full ? "Map: everything (what the participant had not found included)" : "Map: what the participant had found";
    this.show(this.k);
  }

  toggle() {
    if (this.playing) this.pause();
    else this.play();
  }

  play() {
    if (this.k >= this.lastTick) this.show(0);
    this.playing = true;
    this.anchor = { wall: performance.now(), tick: this.k };
    playButton.textContent = "Pause";
    playButton.setAttribute("aria-pressed", "true");
    root.dataset.playing = "true";
    requestAnimationFrame(this._frame);
  }

  pause() {
    this.playing = false;
    playButton.textContent = "Play";
    playButton.setAttribute("aria-pressed", "false");
    root.dataset.playing = "false";
    this.show(this.k);
  }

  _frame(now) {
    if (!this.playing) return;
    let k = this.anchor.tick + Math.floor(((now - this.anchor.wall) / 1000) * this.tickRate * this.speed);
    if (k > this.frames.last && this.frames.last < this.lastTick) {
      // the rest of the replay is still on its way: wait at the last tick loaded
      k = this.frames.last;
      this.anchor = { wall: now, tick: k };
    }
    if (k !== this.k) this.show(k, { plots: false });
    if (this.k >= this.lastTick) this.pause();
    else requestAnimationFrame(this._frame);
  }
}

function showCheck(data) {
  const check = data.check;
  checkText.replaceChildren();
  if (check.ok && !data.done) {
    checkText.className = "replay-check";
    checkText.textContent = `Ticks 1 to ${data.to} replay as logged; replaying the rest (to tick ${data.last_tick})…`;
    return;
  }
  if (check.ok) {
    checkText.className = "replay-check ok";
    checkText.textContent = `Every one of the ${check.ticks} ticks replays as logged ` +
      "(the answer to every input, the messages, the game events and the outcome" +
      (check.controller_checked ? "; the controller, run again, issued the logged controls and trust windows)."
        : `; the controller's decisions not checked: ${check.controller_note}).`);
    return;
  }
  checkText.className = "replay-check differs";
  checkText.setAttribute("role", "alert");
  checkText.append(document.createTextNode(
    `The replay differs at tick ${check.differs_at}: the log does not match the game its seed and inputs give. ` +
    `${check.message}` + (check.differing_ticks.length > 1 ? ` (ticks differing: ${check.differing_ticks.join(", ")})` : "") + " "));
  const go = document.createElement("button");
  go.type = "button";
  go.className = "btn btn-small";
  go.textContent = `Go to tick ${check.differs_at}`;
  go.addEventListener("click", () => player.seek(check.differs_at));
  checkText.append(go);
  root.dataset.differsAt = String(check.differs_at);
}

function bindControls() {
  playButton.addEventListener("click", () => player.toggle());
  for (const b of stepButtons) b.addEventListener("click", () => player.seek(player.k + Number(b.dataset.step)));
  for (const b of jumpButtons) b.addEventListener("click", () => player.jump(b.dataset.jump));
  speedSelect.addEventListener("change", () => player.setSpeed(Number(speedSelect.value)));
  scrubber.addEventListener("input", () => player.seek(Number(scrubber.value)));
  for (const r of viewRadios) r.addEventListener("change", () => player.setFull(r.value === "full" && r.checked));
  document.addEventListener("keydown", onKey);
  for (const el of [playButton, scrubber, ...stepButtons]) el.disabled = false;
  grown();
}

/** The scrubber reaches as far as the replay is loaded. */
function grown() {
  scrubber.max = String(player.frames.last);
  lastText.textContent = String(player.lastTick);
  root.dataset.loadedTo = String(player.frames.last);
  player._jumps();
}

/** The keyboard shortcuts; a focused control keeps the keys it handles itself. */
function onKey(event) {
  if (event.ctrlKey || event.metaKey || event.altKey) return;
  const target = event.target;
  const tag = target && target.tagName;
  const native = tag === "SELECT" || (tag === "INPUT" && target.type !== "button");
  const key = event.key;
  let done = true;
  if ((key === " " || key === "Enter") && (tag === "BUTTON" || tag === "A" || native)) return;
  if (key.startsWith("Arrow") && native) return;
  const tenSeconds = 10 * player.tickRate;
  if (key === " " || key === "k" || key === "K") player.toggle();
  else if (key === "ArrowRight") player.seek(player.k + (event.shiftKey ? tenSeconds : 1));
  else if (key === "ArrowLeft") player.seek(player.k - (event.shiftKey ? tenSeconds : 1));
  else if (key === "Home" && !native) player.seek(0);
  else if (key === "End" && !native) player.seek(player.frames.last);
  else if (key === "+" || key === "=") player.setSpeed(SPEEDS[Math.min(SPEEDS.length - 1, SPEEDS.indexOf(player.speed) + 1)]);
  else if (key === "-" || key === "_") player.setSpeed(SPEEDS[Math.max(0, SPEEDS.indexOf(player.speed) - 1)]);
  else if (key === "n" || key === "N") player.jump("command", event.shiftKey ? -1 : 1);
  else if (key === "r" || key === "R") player.jump("repair", event.shiftKey ? -1 : 1);
  else if (key === "d" || key === "D") player.jump("trust_drop", event.shiftKey ? -1 : 1);
  else if (key === "v" || key === "V") player.setFull(!player.full);
  else done = false;
  if (done) event.preventDefault();
}

let player = null;
const started = performance.now();

async function piece(from, to) {
  const response = await fetch(`/console/api/trials/${encodeURIComponent(token)}/replay?from=${from}&to=${to}`, {
    headers: { Accept: "application/json" },
  });
  if (!response.ok) throw new Error(`the server answered ${response.status}`);
  return response.json();
}

async function load() {
  let data = await piece(0, FIRST_PIECE);
  player = new Player(data);
  player.show(0);
  root.dataset.firstFrameMs = (performance.now() - started).toFixed(1);
  showCheck(data);
  bindControls();
  root.dataset.ready = "true";
  window.__replay = {
    get tick() { return player.k; },
    get digest() { return player.frames.digests[player.k]; },
    state: () => player.state,
    view: () => player.view,
    seek: (k) => player.seek(k),
  };
  while (!data.done && data.to >= data.from) {
    data = await piece(player.frames.last, player.frames.last + PIECE);
    player.frames.extend(data);
    player.lastTick = data.last_tick;
    grown();
    showCheck(data);
  }
  root.dataset.loaded = "true";
  root.dataset.allFramesMs = (performance.now() - started).toFixed(1);
}

load().catch((err) => {
  console.error(err);
  checkText.className = "replay-check differs";
  checkText.setAttribute("role", "alert");
  checkText.textContent = `The replay could not be made: ${err.message || err}`;
});
