// The workspace map on a <canvas>: buildings with their known state, the shelter, the gas
// leak when the participant knows of it, and H, R1, R2 moving smoothly between ticks.
//
// Smooth movement: every tick's positions are kept as samples stamped with game time. A game
// clock estimated from the arrival of ticks (time_scale game seconds per wall second) runs
// slightly (RENDER_LAG ticks) behind the newest sample, and members are drawn at positions
// interpolated between the two samples around that time. Nothing is extrapolated past the
// newest sample, so a pause or a lost connection freezes the picture where it truly is.

import { _ } from "./i18n.js";
import { HUMAN, SHELTER, buildingStatus } from "./labels.js";

const RENDER_LAG = 1.25; // ticks
const MAX_SAMPLES = 12;
const OFFSET_WINDOW = 10; // arrivals

export const COLORS = {
  ground: "#f3f5f1",
  grid: "#e2e7df",
  border: "#c9d1c6",
  // the four building states stay apart (CIELAB distance >= 20) under protanopia, deuteranopia
  // and tritanopia (tests/web/test_palette.py); each also has its own symbol
  unknown: "#b4bcc6",
  fire: "#e0452b",
  victims: "#f0a92c",
  resolved: "#138a72",
  shelter: "#34506f",
  human: "#1f63e0",
  robot: "#17914a",
  injured: "#d7263d",
  treated: "#f7f7f7",
  uninjured: "#ffffff",
  gas: "#8a3ffc",
  select: "#17914a",
  text: "#1d2530",
};

/**
 * Estimates the current game time from the stream of ticks. The wall-clock offset of the
 * stream is the smallest among the last few arrivals (the least delayed); an arrival much
 * later than that (a pause, a stall, a reconnect) starts the estimate afresh.
 */
export class GameClock {
  constructor() {
    this.reset(0, 1, 1); // until the first state says the trial's time scale and tick rate
  }

  /**
   * @param {number} time  game time (s)
   * @param {number} timeScale  game seconds per wall second (the state message's time_scale)
   * @param {number} tickRate  ticks per game second (its tick_rate)
   */
  reset(time, timeScale, tickRate) {
    this.timeScale = timeScale;
    this.tickRate = tickRate;
    this.last = time;
    this.offsets = []; // wall ms minus game time in wall ms, of recent arrivals
    this.running = true;
  }

  get offset() {
    return this.offsets.length ? Math.min(...this.offsets) : null;
  }

  get tickMs() {
    return 1000 / (this.tickRate * this.timeScale);
  }

  /** A tick off the cadence (run early for an input): newest game time, no offset sample. */
  extend(time) {
    this.last = Math.max(this.last, time);
  }

  /** A tick with game time `time` arrived at wall time `now` (ms). */
  observe(time, now) {
    this.last = time;
    const offset = now - (time * 1000) / this.timeScale;
    const current = this.offset;
    if (current !== null && offset - current > 3 * this.tickMs + 50) this.offsets = [];
    this.offsets.push(offset);
    if (this.offsets.length > OFFSET_WINDOW) this.offsets.shift();
  }

  /** Game time to draw at wall time `now`: a little behind the newest tick, never past it. */
  renderTime(now) {
    const offset = this.offset;
    if (offset === null || !this.running) return this.last;
    const estimate = ((now - offset) * this.timeScale) / 1000;
    return Math.min(this.last, estimate - RENDER_LAG / this.tickRate);
  }
}

/** Time-stamped positions of the team members. */
export class Motion {
  constructor() {
    this.samples = [];
  }

  reset(time, positions) {
    this.samples = [{ t: time, p: clonePositions(positions) }];
  }

  add(time, positions) {
    const last = this.samples[this.samples.length - 1];
    if (last && time <= last.t) {
      last.p = clonePositions(positions);
      return;
    }
    this.samples.push({ t: time, p: clonePositions(positions) });
    if (this.samples.length > MAX_SAMPLES) this.samples.shift();
  }

  /** Positions at game time `t`, interpolated linearly between samples. */
  at(t) {
    const s = this.samples;
    if (!s.length) return {};
    if (t <= s[0].t) return s[0].p;
    const last = s[s.length - 1];
    if (t >= last.t) return last.p;
    let i = s.length - 1;
    while (i > 0 && s[i - 1].t > t) i -= 1;
    const a = s[i - 1];
    const b = s[i];
    const f = (t - a.t) / (b.t - a.t || 1);
    const out = {};
    for (const name of Object.keys(b.p)) {
      const pa = a.p[name] || b.p[name];
      const pb = b.p[name];
      out[name] = { x: pa.x + (pb.x - pa.x) * f, y: pa.y + (pb.y - pa.y) * f };
    }
    return out;
  }
}

function clonePositions(positions) {
  const out = {};
  for (const [name, p] of Object.entries(positions || {})) out[name] = { x: p.x, y: p.y };
  return out;
}

export class MapView {
  /**
   * @param {HTMLCanvasElement} canvas
   * @param {object} options  onPick(target, event) when a building or the shelter is clicked
   */
  constructor(canvas, { onPick = () => {}, onHover = () => {} } = {}) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.onPick = onPick;
    this.onHover = onHover;
    this.view = null;
    this.clock = new GameClock();
    this.motion = new Motion();
    this.selected = null; // building chosen in the command panel (Go!)
    this.pointed = null; // building the hovered message is about
    this.hover = null;
    this.size = 0;
    this.dpr = 1;
    this.frames = 0;
    this._resize = this._resize.bind(this);
    this._frame = this._frame.bind(this);
    this.box = canvas.closest(".map-box") || canvas.parentElement;
    new ResizeObserver(this._resize).observe(this.box);
    canvas.addEventListener("click", (e) => {
      const target = this._hit(e);
      if (target !== null) this.onPick(target, e);
    });
    canvas.addEventListener("mousemove", (e) => {
      const target = this._hit(e);
      if (target !== this.hover) {
        this.hover = target;
        canvas.style.cursor = target === null ? "default" : "pointer";
        this.onHover(target);
      }
    });
    canvas.addEventListener("mouseleave", () => {
      this.hover = null;
      this.onHover(null);
    });
    this._resize();
    requestAnimationFrame(this._frame);
  }

  /** A full state: start the clock and the motion afresh. */
  setState(view, { time, timeScale, tickRate }) {
    this.view = view;
    // The state is a snapshot, not part of the tick cadence: the clock starts with the next tick.
    this.clock.reset(time, timeScale, tickRate);
    this.motion.reset(time, view.positions);
  }

  /**
   * A tick: the view has been patched already. A tick that applied the participant's input
   * may have run early (the server runs it at once rather than at its slot), so it says
   * nothing of the stream's cadence: `onCadence` false keeps it out of the clock's estimate.
   */
  tick(view, time, onCadence = true) {
    this.view = view;
    if (onCadence) this.clock.observe(time, performance.now());
    else this.clock.extend(time);
    this.motion.add(time, view.positions);
  }

  setRunning(running) {
    if (running && !this.clock.running) this.clock.offsets = []; // resume: re-estimate
    this.clock.running = running;
  }

  /** Where each member is drawn now (for tests and the accessible summary). */
  drawnPositions(now = performance.now()) {
    return this.motion.at(this.clock.renderTime(now));
  }

  // -- geometry ----------------------------------------------------------------------------
  get mapSize() {
    return this.view ? this.view.map_size : 0; // no grid until the first view
  }

  get buildingSize() {
    return this.view ? this.view.building_size : 0;
  }

  get pad() {
    return Math.max(10, this.size * 0.03);
  }

  get scale() {
    return (this.size - 2 * this.pad) / this.mapSize;
  }

  sx(x) {
    return this.pad + x * this.scale;
  }

  sy(y) {
    return this.pad + (this.mapSize - y) * this.scale; // y grows upwards, as on a plot
  }

  _world(e) {
    const r = this.canvas.getBoundingClientRect();
    const px = e.clientX - r.left;
    const py = e.clientY - r.top;
    return { x: (px - this.pad) / this.scale, y: this.mapSize - (py - this.pad) / this.scale };
  }

  _hit(e) {
    if (!this.view) return null;
    const w = this._world(e);
    const half = this.buildingSize / 2 + 1;
    for (const b of this.view.buildings || []) {
      if (Math.abs(w.x - b.x) <= half && Math.abs(w.y - b.y) <= half) return b.id;
    }
    const s = this.view.shelter;
    if (s && Math.abs(w.x - s.x) <= half && Math.abs(w.y - s.y) <= half) return SHELTER;
    return null;
  }

  _resize() {
    const rect = this.box.getBoundingClientRect();
    const size = Math.max(200, Math.floor(Math.min(rect.width, rect.height || rect.width)));
    this.dpr = window.devicePixelRatio || 1;
    this.size = size;
    this.canvas.style.width = `${size}px`;
    this.canvas.style.height = `${size}px`;
    this.canvas.width = Math.round(size * this.dpr);
    this.canvas.height = Math.round(size * this.dpr);
  }

  // -- drawing -----------------------------------------------------------------------------
  _frame() {
    try {
      this.draw(performance.now());
    } finally {
      requestAnimationFrame(this._frame);
    }
  }

  draw(now) {
    const ctx = this.ctx;
    ctx.setTransform(this.dpr, 0, 0, this.dpr, 0, 0);
    ctx.clearRect(0, 0, this.size, this.size);
    this._ground();
    if (!this.view) return;
    this.frames += 1;
    const v = this.view;
    const layout = this._layout(v, this.drawnPositions(now));
    this._tethers(layout.members); // under the buildings: a member in a building points into it
    this._shelter(v.shelter, v.delivered || 0, layout.shelter);
    for (const item of layout.buildingItems) this._building(item, v.gas);
    this._members(layout.members, v);
    this.layout = layout.public;
    window.__mapLayout = this.layout;
  }

  // -- layout ------------------------------------------------------------------------------
  /**
   * Where everything goes this frame, in CSS pixels of the canvas. Building labels, victim
   * markers, gas tags and the shelter caption are "protected" boxes: a member's circle is
   * drawn at the free spot nearest its true position, so none of them is ever covered.
   */
  _layout(v, pos) {
    const ctx = this.ctx;
    const protectedBoxes = [];
    const buildingItems = [];
    const labels = [];
    const markers = [];
    const tags = [];
    const icons = [];
    for (const b of v.buildings || []) {
      const sq = this._square(b.x, b.y);
      const status = buildingStatus(b);
      const labelPx = Math.max(10, sq.s * 0.2);
      ctx.font = this._font(labelPx, 700);
      const text = `B${b.id}`;
      const label = {
        building: b.id, text,
        box: box(sq.left + 2, sq.top + 2, ctx.measureText(text).width + 2, labelPx + 2),
      };
      const victims = this._victimSpots(b.victims || [], sq);
      const icon = { building: b.id, status, box: this._iconBox(status, sq) };
      const item = { b, sq, status, label, labelPx, victims, tag: null };
      if (v.gas && v.gas.building === b.id) item.tag = this._gasTagBox(v.gas, sq);
      buildingItems.push(item);
      labels.push(label);
      icons.push(icon);
      protectedBoxes.push(label.box, icon.box);
      victims.forEach((m, i) => {
        const marker = { building: b.id, index: i, state: m.state, box: box(m.x - m.r, m.y - m.r, 2 * m.r, 2 * m.r) };
        markers.push(marker);
        protectedBoxes.push(marker.box);
      });
      if (item.tag) {
        tags.push({ building: b.id, text: item.tag.text, box: item.tag.box });
        protectedBoxes.push(item.tag.box);
      }
    }
    const shelter = v.shelter ? this._shelterCaption(v.shelter, v.delivered || 0) : null;
    if (shelter) {
      labels.push({ building: SHELTER, text: shelter.text, box: shelter.box });
      protectedBoxes.push(shelter.box);
    }
    const r = this.memberRadius;
    const names = [HUMAN, ...v.robots].filter((n) => pos[n]);
    const members = this._place(
      names.map((n) => ({ name: n, at: { x: this.sx(pos[n].x), y: this.sy(pos[n].y) } })),
      r, protectedBoxes,
    );
    const round = (b) => ({ x: +b.x.toFixed(2), y: +b.y.toFixed(2), w: +b.w.toFixed(2), h: +b.h.toFixed(2) });
    return {
      buildingItems,
      shelter,
      members,
      public: {
        size: this.size,
        members: members.map((m) => ({
          name: m.name, x: +m.x.toFixed(2), y: +m.y.toFixed(2), r: m.r,
          at: { x: +m.at.x.toFixed(2), y: +m.at.y.toFixed(2) },
        })),
        labels: labels.map((l) => ({ building: l.building, text: l.text, box: round(l.box) })),
        markers: markers.map((m) => ({ ...m, box: round(m.box) })),
        tags: tags.map((t) => ({ ...t, box: round(t.box) })),
        icons: icons.map((i) => ({ ...i, box: round(i.box) })),
      },
    };
  }

  /** The drawn radius of a member's circle, its white ring included. */
  get memberRadius() {
    return Math.max(9, 2.4 * this.scale) + 1;
  }

  /**
   * Each member at the free spot nearest its true position `at`: first the spot itself, then
   * rings of candidates around it, none overlapping a protected box, the canvas edge or a
   * member placed before. On a ring the direction used last frame wins, so a member walking
   * past a label slides round it instead of jumping from side to side.
   */
  _place(items, r, boxes) {
    const step = Math.max(2, r * 0.3);
    const rings = 24;
    const directions = 24;
    const placed = [];
    const margin = 1.5;
    const free = (x, y) => {
      if (x < r || y < r || x > this.size - r || y > this.size - r) return false;
      for (const b of boxes) if (circleHitsBox(x, y, r + margin, b)) return false;
      for (const p of placed) if (Math.hypot(p.x - x, p.y - y) < 2 * r + margin) return false;
      return true;
    };
    this._lastOffsets = this._lastOffsets || {};
    for (const item of items) {
      const { x: ax, y: ay } = item.at;
      let spot = free(ax, ay) ? { x: ax, y: ay } : null;
      if (!spot) {
        const last = this._lastOffsets[item.name];
        for (let k = 1; k <= rings && !spot; k += 1) {
          const dist = k * step;
          if (last && Math.abs(Math.hypot(last.dx, last.dy) - dist) < step / 2 && free(ax + last.dx, ay + last.dy)) {
            spot = { x: ax + last.dx, y: ay + last.dy };
            break;
          }
          const prefer = last ? Math.atan2(last.dy, last.dx) : -Math.PI / 4; // up and right
          let best = null;
          for (let d = 0; d < directions; d += 1) {
            const a = (2 * Math.PI * d) / directions;
            const x = ax + Math.cos(a) * dist;
            const y = ay + Math.sin(a) * dist;
            if (!free(x, y)) continue;
            const turn = Math.abs(Math.atan2(Math.sin(a - prefer), Math.cos(a - prefer)));
            if (!best || turn < best.turn) best = { x, y, turn };
          }
          if (best) spot = { x: best.x, y: best.y };
        }
      }
      if (!spot) spot = { x: ax, y: ay }; // nowhere free (a crowded corner): stay put
      this._lastOffsets[item.name] = { dx: spot.x - ax, dy: spot.y - ay };
      placed.push({ name: item.name, at: item.at, x: spot.x, y: spot.y, r });
    }
    return placed;
  }

  /** The box of the symbol that carries a building's state (flames, ?, !, ✓). */
  _iconBox(status, { left, top, s }) {
    if (status === "victims") return box(left + s * 0.64, top + s * 0.1, s * 0.28, s * 0.4);
    if (status === "fire") return box(left + s * 0.2, top + s * 0.2, s * 0.6, s * 0.57);
    if (status === "resolved") return box(left + s * 0.22, top + s * 0.3, s * 0.58, s * 0.42);
    return box(left + s * 0.3, top + s * 0.28, s * 0.4, s * 0.44);
  }

  _victimSpots(victims, { left, top, s }) {
    const n = victims.length;
    if (!n) return [];
    const r = Math.min(s * 0.13, (s * 0.9) / (2 * n + 1));
    const y = top + s - r - s * 0.08;
    const gap = (s - 2 * r * n) / (n + 1);
    return victims.map((v, i) => ({ x: left + gap * (i + 1) + r * (2 * i + 1), y, r, state: v.state }));
  }

  _gasTagBox(gas, { left, top, s }) {
    let text;
    if (gas.shut) text = _("Gas shut");
    else if (typeof gas.density === "number") text = _("Gas {density}%", { density: Math.round(gas.density * 100) });
    else text = _("Gas leak");
    const px = Math.max(10, s * 0.19);
    this.ctx.font = this._font(px, 700);
    const w = this.ctx.measureText(text).width + 10;
    const h = Math.max(15, s * 0.28);
    let y = top - h - 5; // above the building, or below it at the map's top edge
    if (y < 1) y = top + s + 4;
    return { text, px, box: box(left + s / 2 - w / 2, y, w, h) };
  }

  _shelterCaption(s, delivered) {
    const { left, top, s: side } = this._square(s.x, s.y);
    const px = Math.max(10, side * 0.2);
    const text = delivered > 0 ? _("Shelter · {delivered} safe", { delivered }) : _("Shelter");
    this.ctx.font = this._font(px, 700);
    const w = this.ctx.measureText(text).width;
    // under the house (above it at the map's bottom edge)
    const below = top + side + 3 + px < this.size - 2;
    const y = below ? top + side + 3 : top - side * 0.06 - 2 - px;
    return { text, px, box: box(left + side / 2 - w / 2, y, w, px + 1) };
  }

  _tethers(members) {
    const ctx = this.ctx;
    for (const m of members) {
      const d = Math.hypot(m.x - m.at.x, m.y - m.at.y);
      if (d < m.r * 0.6) continue;
      ctx.save();
      ctx.strokeStyle = m.name === HUMAN ? "rgba(31,99,224,0.75)" : "rgba(23,145,74,0.75)";
      ctx.lineWidth = 2;
      ctx.beginPath();
      ctx.moveTo(m.x, m.y);
      ctx.lineTo(m.at.x, m.at.y);
      ctx.stroke();
      ctx.restore();
    }
  }

  _ground() {
    const ctx = this.ctx;
    const { pad, size } = this;
    ctx.fillStyle = COLORS.ground;
    ctx.fillRect(pad, pad, size - 2 * pad, size - 2 * pad);
    ctx.strokeStyle = COLORS.grid;
    ctx.lineWidth = 1;
    ctx.beginPath();
    for (let m = 10; m < this.mapSize; m += 10) {
      const x = Math.round(this.sx(m)) + 0.5;
      const y = Math.round(this.sy(m)) + 0.5;
      ctx.moveTo(x, pad);
      ctx.lineTo(x, size - pad);
      ctx.moveTo(pad, y);
      ctx.lineTo(size - pad, y);
    }
    ctx.stroke();
    ctx.strokeStyle = COLORS.border;
    ctx.strokeRect(pad + 0.5, pad + 0.5, size - 2 * pad - 1, size - 2 * pad - 1);
  }

  _square(x, y) {
    const s = this.buildingSize * this.scale;
    return { left: this.sx(x) - s / 2, top: this.sy(y) - s / 2, s };
  }

  _font(px, weight = 600) {
    return `${weight} ${Math.round(px)}px system-ui, -apple-system, "Segoe UI", sans-serif`;
  }

  _shelter(s, delivered, caption) {
    if (!s) return;
    const ctx = this.ctx;
    const { left, top, s: side } = this._square(s.x, s.y);
    ctx.fillStyle = COLORS.shelter;
    roundRect(ctx, left, top + side * 0.28, side, side * 0.72, 3);
    ctx.fill();
    ctx.beginPath(); // roof
    ctx.moveTo(left - side * 0.08, top + side * 0.32);
    ctx.lineTo(left + side / 2, top - side * 0.02);
    ctx.lineTo(left + side * 1.08, top + side * 0.32);
    ctx.closePath();
    ctx.fill();
    if (caption) {
      ctx.textAlign = "center";
      ctx.textBaseline = "top";
      ctx.font = this._font(caption.px, 700);
      ctx.fillStyle = COLORS.shelter;
      ctx.fillText(caption.text, caption.box.x + caption.box.w / 2, caption.box.y);
    }
    if (this.hover === SHELTER) this._outline(left, top, side, "#0b1320", []);
  }

  _building(item, gas) {
    const ctx = this.ctx;
    const { b, status, label } = item;
    const { left, top, s } = item.sq;
    const hasGas = gas && gas.building === b.id;
    if (hasGas && !gas.shut) this._gasCloud(b, gas);
    ctx.fillStyle = COLORS[status];
    roundRect(ctx, left, top, s, s, 3);
    ctx.fill();
    // the state is carried by a symbol too, not by colour alone
    if (status === "fire") this._flames(left + s / 2, top + s * 0.62, s * 0.5);
    if (status === "resolved") this._check(left + s / 2, top + s * 0.5, s * 0.28);
    if (status === "unknown") this._glyph("?", left + s / 2, top + s * 0.52, s * 0.34, COLORS.text);
    if (status === "victims") this._glyph("!", left + s * 0.78, top + s * 0.3, s * 0.3, COLORS.text);
    for (const m of item.victims) drawVictim(ctx, m.x, m.y, m.r, m.state);
    ctx.font = this._font(item.labelPx, 700);
    ctx.textAlign = "left";
    ctx.textBaseline = "top";
    ctx.fillStyle = status === "victims" || status === "unknown" ? COLORS.text : "#fff";
    ctx.fillText(label.text, label.box.x + 1, label.box.y + 1);
    if (item.tag) this._gasTag(gas, item.tag, left, top, s);
    if (this.selected === b.id) this._outline(left, top, s, COLORS.select, [5, 3], 2.5, 4);
    if (this.pointed === b.id) this._outline(left, top, s, COLORS.human, [], 3.5, 7);
    if (this.hover === b.id) this._outline(left, top, s, "#0b1320", [], 2, 2);
  }

  _glyph(text, x, y, px, color) {
    const ctx = this.ctx;
    ctx.fillStyle = color;
    ctx.font = this._font(Math.max(11, px), 800);
    ctx.textAlign = "center";
    ctx.textBaseline = "middle";
    ctx.fillText(text, x, y);
  }

  _outline(left, top, s, color, dash, width = 2, grow = 2) {
    const ctx = this.ctx;
    ctx.save();
    ctx.setLineDash(dash);
    ctx.strokeStyle = color;
    ctx.lineWidth = width;
    roundRect(ctx, left - grow, top - grow, s + 2 * grow, s + 2 * grow, 4);
    ctx.stroke();
    ctx.restore();
  }

  _gasCloud(b, gas) {
    const ctx = this.ctx;
    const density = typeof gas.density === "number" ? gas.density : 0.5;
    const r = (this.buildingSize * (0.75 + 0.55 * density)) * this.scale;
    const grad = ctx.createRadialGradient(this.sx(b.x), this.sy(b.y), r * 0.3, this.sx(b.x), this.sy(b.y), r);
    grad.addColorStop(0, `rgba(138,63,252,${0.18 + 0.35 * density})`);
    grad.addColorStop(1, "rgba(138,63,252,0)");
    ctx.fillStyle = grad;
    ctx.beginPath();
    ctx.arc(this.sx(b.x), this.sy(b.y), r, 0, Math.PI * 2);
    ctx.fill();
  }

  _gasTag(gas, tag, left, top, s) {
    const ctx = this.ctx;
    const { x, y, w, h } = tag.box;
    ctx.font = this._font(tag.px, 700);
    ctx.fillStyle = gas.shut ? "#6b7280" : COLORS.gas;
    roundRect(ctx, x, y, w, h, h / 2);
    ctx.fill();
    ctx.fillStyle = "#fff";
    ctx.textAlign = "center";
    ctx.textBaseline = "middle";
    ctx.fillText(tag.text, x + w / 2, y + h / 2 + 0.5);
    if (!gas.shut && typeof gas.density === "number") {
      // density bar along the building's top edge
      ctx.fillStyle = "rgba(0,0,0,0.25)";
      ctx.fillRect(left, top - 3, s, 3);
      ctx.fillStyle = COLORS.gas;
      ctx.fillRect(left, top - 3, s * Math.min(1, gas.density), 3);
    }
  }

  _flames(cx, cy, w) {
    const ctx = this.ctx;
    const flame = (x, y, h, color) => {
      ctx.fillStyle = color;
      ctx.beginPath();
      ctx.moveTo(x, y - h);
      ctx.bezierCurveTo(x + h * 0.55, y - h * 0.45, x + h * 0.45, y, x, y);
      ctx.bezierCurveTo(x - h * 0.45, y, x - h * 0.55, y - h * 0.45, x, y - h);
      ctx.fill();
    };
    flame(cx - w * 0.28, cy + w * 0.22, w * 0.55, "#ffb020");
    flame(cx + w * 0.28, cy + w * 0.22, w * 0.55, "#ffb020");
    flame(cx, cy + w * 0.25, w * 0.85, "#ffd23f");
    flame(cx, cy + w * 0.25, w * 0.45, "#fff3c4");
  }

  _check(cx, cy, r) {
    const ctx = this.ctx;
    ctx.save();
    ctx.strokeStyle = "rgba(255,255,255,0.95)";
    ctx.lineWidth = Math.max(2, r * 0.35);
    ctx.lineCap = "round";
    ctx.lineJoin = "round";
    ctx.beginPath();
    ctx.moveTo(cx - r * 0.9, cy);
    ctx.lineTo(cx - r * 0.25, cy + r * 0.65);
    ctx.lineTo(cx + r, cy - r * 0.6);
    ctx.stroke();
    ctx.restore();
  }

  _members(drawn, v) {
    const ctx = this.ctx;
    const h = v.human || {};
    const me = drawn.find((d) => d.name === HUMAN);
    if (me && h.action === "moving" && h.target !== null && h.target !== undefined) {
      const t = h.target === SHELTER ? v.shelter : (v.buildings || []).find((b) => b.id === h.target);
      if (t) {
        ctx.save();
        ctx.setLineDash([4, 4]);
        ctx.strokeStyle = "rgba(31,99,224,0.7)";
        ctx.lineWidth = 2;
        ctx.beginPath();
        ctx.moveTo(me.x, me.y);
        ctx.lineTo(this.sx(t.x), this.sy(t.y));
        ctx.stroke();
        ctx.restore();
      }
    }
    for (const d of drawn) {
      const human = d.name === HUMAN;
      const r = d.r - 1; // the fill; the white ring takes the last pixel
      ctx.beginPath();
      ctx.arc(d.x, d.y, r, 0, Math.PI * 2);
      ctx.fillStyle = human ? COLORS.human : COLORS.robot;
      ctx.shadowColor = "rgba(0,0,0,0.25)";
      ctx.shadowBlur = 4;
      ctx.shadowOffsetY = 1;
      ctx.fill();
      ctx.shadowColor = "transparent";
      ctx.lineWidth = 2;
      ctx.strokeStyle = "#fff";
      ctx.stroke();
      if (human && typeof h.progress === "number" && h.action !== "moving" && h.action !== "idle") {
        ctx.beginPath();
        ctx.arc(d.x, d.y, r - 3, -Math.PI / 2, -Math.PI / 2 + 2 * Math.PI * h.progress);
        ctx.strokeStyle = "#ffd23f"; // inside the circle: the ring covers nothing around it
        ctx.lineWidth = 2.5;
        ctx.stroke();
      }
      ctx.fillStyle = "#fff";
      ctx.font = this._font(Math.max(10, r * 0.95), 700);
      ctx.textAlign = "center";
      ctx.textBaseline = "middle";
      ctx.fillText(d.name, d.x, d.y + 0.5);
    }
  }
}

function box(x, y, w, h) {
  return { x, y, w, h };
}

/** Whether a circle (centre x, y, radius r) overlaps a box. */
export function circleHitsBox(x, y, r, b) {
  const nx = Math.max(b.x, Math.min(x, b.x + b.w));
  const ny = Math.max(b.y, Math.min(y, b.y + b.h));
  return (x - nx) ** 2 + (y - ny) ** 2 < r * r;
}

/** A victim marker: injured (red cross), treated (white with a red cross), uninjured, delivered. */
export function drawVictim(ctx, x, y, r, state) {
  ctx.save();
  ctx.beginPath();
  ctx.arc(x, y, r, 0, Math.PI * 2);
  if (state === "delivered") {
    ctx.setLineDash([2, 2]);
    ctx.strokeStyle = "rgba(255,255,255,0.9)";
    ctx.lineWidth = 1.5;
    ctx.stroke();
    ctx.restore();
    return;
  }
  ctx.fillStyle = state === "injured" ? COLORS.injured : "#ffffff";
  ctx.fill();
  ctx.lineWidth = 1.25;
  ctx.strokeStyle = state === "uninjured" ? "#4b5563" : COLORS.injured;
  ctx.stroke();
  const arm = r * 0.55;
  const thick = Math.max(1.5, r * 0.32);
  if (state === "injured" || state === "treated") {
    ctx.fillStyle = state === "injured" ? "#fff" : COLORS.injured;
    ctx.fillRect(x - arm, y - thick / 2, 2 * arm, thick);
    ctx.fillRect(x - thick / 2, y - arm, thick, 2 * arm);
  } else {
    ctx.fillStyle = "#4b5563"; // uninjured: a head and shoulders
    ctx.beginPath();
    ctx.arc(x, y - r * 0.2, r * 0.28, 0, Math.PI * 2);
    ctx.fill();
    ctx.beginPath();
    ctx.arc(x, y + r * 0.55, r * 0.45, Math.PI, 0);
    ctx.fill();
  }
  ctx.restore();
}

export function roundRect(ctx, x, y, w, h, r) {
  ctx.beginPath();
  ctx.moveTo(x + r, y);
  ctx.arcTo(x + w, y, x + w, y + h, r);
  ctx.arcTo(x + w, y + h, x, y + h, r);
  ctx.arcTo(x, y + h, x, y, r);
  ctx.arcTo(x, y, x + w, y, r);
  ctx.closePath();
}
