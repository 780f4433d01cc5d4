// Trust plots of a trial with uPlot (static/vendor/uplot): per robot the posterior mean with
// its 90% band, the trust level, autonomy as steps, PEM (revolutionary) periods shaded and
// repair messages marked. One point per closed trust window. Each plot is titled by its robot
// ("R1: trust and autonomy") and its series carry the robot's name.

const COLORS = {
  mean: "#1f63e0",
  band: "rgba(31, 99, 224, 0.14)",
  level: "#8f5600", // the legend's text colours (contrast >= 4.5 on white)
  autonomy: "#11773c",
  pem: "rgba(192, 49, 43, 0.10)",
  repair: "#7b3fe4",
  cursor: "#1d2530",
};

export class TrustPlot {
  constructor(box, robot, { width = 560, height = 220, timeLimit = 300, title = null } = {}) {
    this.robot = robot;
    this.windows = [];
    this.autonomy = [];
    this.repairs = [];
    this.timeLimit = timeLimit;
    this.cursor = null; // game time of the replay's cursor (a vertical line), or none
    const self = this;
    this.plot = new uPlot(
      {
        width,
        height,
        title: title || `${robot}: trust and autonomy`,
        scales: { x: { time: false, range: () => [0, self.xMax()] }, y: { range: [0, 1] } },
        axes: [{ label: "game time (s)" }, { label: "trust / autonomy" }],
        series: [
          {},
          { label: `${robot} trust 90% band high`, stroke: "transparent", spanGaps: true, points: { show: false } },
          { label: `${robot} trust 90% band low`, stroke: "transparent", spanGaps: true, points: { show: false } },
          { label: `${robot} trust (posterior mean)`, stroke: COLORS.mean, width: 2, spanGaps: true, points: { show: true, size: 7, fill: COLORS.mean } },
          { label: `${robot} trust level used`, stroke: COLORS.level, dash: [6, 4], spanGaps: true, points: { show: false } },
          { label: `${robot} autonomy`, stroke: COLORS.autonomy, width: 2, paths: uPlot.paths.stepped({ align: 1 }), points: { show: false } },
        ],
        bands: [{ series: [1, 2], fill: COLORS.band }],
        hooks: { drawClear: [(u) => self.shade(u)], draw: [(u) => self.marks(u)] },
        legend: { show: false }, // the page explains the lines (templates/console/_trust_legend.html)
      },
      [[], [], [], [], [], []],
      box,
    );
    this.plot.root.dataset.robot = robot;
    this.plot.root.setAttribute("role", "img");
    this.plot.root.setAttribute("aria-label", `${title || `${robot}: trust and autonomy`} over game time`);
  }

  xMax() {
    const last = this.windows.length ? this.windows[this.windows.length - 1].t_end : 0;
    return Math.max(this.timeLimit || 0, last, 10);
  }

  /** Windows (sorted by t_end), autonomy changes and repair message times of this robot. */
  set({ windows, autonomy, repairs }) {
    if (windows) this.windows = windows.filter((w) => w.robot === this.robot);
    if (autonomy) this.autonomy = autonomy.filter((a) => a.robot === this.robot && a.level !== null);
    if (repairs) this.repairs = repairs;
    this.redraw();
  }

  /** The replay's cursor at game time `t` (null: none); only the marks are drawn again. */
  setCursor(t) {
    if (t === this.cursor) return;
    this.cursor = t;
    this.plot.redraw(false, false);
  }

  addWindows(windows) {
    const mine = windows.filter((w) => w.robot === this.robot);
    if (!mine.length) return;
    this.windows = this.windows.concat(mine).sort((a, b) => a.t_end - b.t_end);
    this.redraw();
  }

  addRepairs(times) {
    if (!times.length) return;
    this.repairs = this.repairs.concat(times);
    this.redraw();
  }

  redraw() {
    // x: the window ends, plus the times of autonomy changes (autonomy is a step function)
    const xs = new Set(this.windows.map((w) => w.t_end));
    for (const a of this.autonomy) xs.add(a.time);
    const x = [...xs].sort((a, b) => a - b);
    const byEnd = new Map(this.windows.map((w) => [w.t_end, w]));
    const hi = [];
    const lo = [];
    const mean = [];
    const level = [];
    const aut = [];
    let current = null;
    let k = 0;
    const changes = [...this.autonomy].sort((a, b) => a.time - b.time);
    for (const t of x) {
      while (k < changes.length && changes[k].time <= t) current = changes[k++].level;
      const w = byEnd.get(t);
      hi.push(w ? w.hi : null);
      lo.push(w ? w.lo : null);
      mean.push(w ? w.mean : null);
      level.push(w ? w.level : null);
      aut.push(current);
    }
    this.plot.setData([x, hi, lo, mean, level, aut]);
    this.plot.root.dataset.points = String(this.windows.length);
  }

  shade(u) {
    const ctx = u.ctx;
    const { top, height } = u.bbox;
    ctx.save();
    ctx.fillStyle = COLORS.pem;
    for (const w of this.windows) {
      if (w.period !== "revolutionary") continue;
      const x0 = u.valToPos(w.t_start, "x", true);
      const x1 = u.valToPos(w.t_end, "x", true);
      ctx.fillRect(x0, top, Math.max(1, x1 - x0), height);
    }
    ctx.restore();
  }

  marks(u) {
    const ctx = u.ctx;
    const { top, height } = u.bbox;
    ctx.save();
    ctx.strokeStyle = COLORS.repair;
    ctx.lineWidth = 1.5 * (window.devicePixelRatio || 1);
    for (const t of this.repairs) {
      const x = u.valToPos(t, "x", true);
      ctx.beginPath();
      ctx.moveTo(x, top);
      ctx.lineTo(x, top + height);
      ctx.stroke();
    }
    if (this.cursor !== null) {
      const x = u.valToPos(this.cursor, "x", true);
      ctx.strokeStyle = COLORS.cursor;
      ctx.setLineDash([4 * (window.devicePixelRatio || 1), 3 * (window.devicePixelRatio || 1)]);
      ctx.beginPath();
      ctx.moveTo(x, top);
      ctx.lineTo(x, top + height);
      ctx.stroke();
    }
    ctx.restore();
  }
}

/** Repair message times of `robot` from a message log. */
export function repairTimes(messages, robot) {
  return messages.filter((m) => m.strategy && m.sender === robot).map((m) => m.time);
}
