// Interaction data of a study page (the game's too): tab hidden/shown, window blurred/focused,
// fullscreen entered/left, window resized, and round-trip samples to the server. Batched and
// sent to the page's data-interaction-url; on leaving the page with sendBeacon. Each event has
// the game tick it happened at (the game page's data-tick) and the page's clock (ms).

const root = /** @type {HTMLElement | null} */ (document.querySelector("[data-interaction-url]"));
if (root) {
  const url = root.dataset.interactionUrl;
  const queue = [];
  const seen = {}; // kind -> events added (the queue empties as it is sent)
  const MAX_BATCH = 50;
  const tick = () => {
    const t = document.getElementById("play")?.dataset.tick;
    return t === undefined || t === "" ? null : Number(t);
  };
  const add = (kind, value = null) => {
    seen[kind] = (seen[kind] || 0) + 1;
    if (queue.length >= 500) queue.shift(); // never unbounded: the oldest go first
    queue.push({
      kind,
      value,
      tick: tick(),
      t: Math.round(performance.now()),
      width: window.innerWidth,
      height: window.innerHeight,
    });
  };
  let lastRtt = null;
  const flush = async () => {
    const events = queue.splice(0, MAX_BATCH);
    if (lastRtt !== null) {
      events.push({ kind: "rtt", value: lastRtt, tick: tick(), t: Math.round(performance.now()),
        width: window.innerWidth, height: window.innerHeight });
      lastRtt = null;
    }
    const started = performance.now();
    try {
      const r = await fetch(url, {
        method: "POST",
        headers: { "Content-Type": "application/json" },
        body: JSON.stringify({ events }),
        keepalive: true,
      });
      if (r.ok) lastRtt = Math.round(performance.now() - started);
      else if (r.status >= 500) queue.unshift(...events.filter((e) => e.kind !== "rtt"));
    } catch {
      queue.unshift(...events.filter((e) => e.kind !== "rtt")); // offline: try again later
    }
  };
  document.addEventListener("visibilitychange", () => {
    add(document.visibilityState === "hidden" ? "hidden" : "visible");
    if (document.visibilityState === "hidden") beacon();
  });
  window.addEventListener("blur", () => add("blur"));
  window.addEventListener("focus", () => add("focus"));
  document.addEventListener("fullscreenchange", () =>
    add(document.fullscreenElement ? "fullscreen_enter" : "fullscreen_exit"));
  let resizing = null;
  window.addEventListener("resize", () => {
    clearTimeout(resizing);
    resizing = setTimeout(() => add("resize"), 250); // one event per resize gesture
  });
  const beacon = () => {
    if (!queue.length) return;
    const events = queue.splice(0, MAX_BATCH);
    const body = new Blob([JSON.stringify({ events })], { type: "application/json" });
    if (!navigator.sendBeacon(url, body)) queue.unshift(...events);
  };
  window.addEventListener("pagehide", beacon);
  add("load");
  flush();
  setInterval(flush, Number(root.dataset.interactionPeriod || 10000));
  window.sartrustInteractions = { flush, queue, seen }; // for tests and the curious
}
