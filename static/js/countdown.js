// A study page's time limit: counts down the seconds the server gave and, at zero, asks the
// server for the participant's page again (the server enforces the limit and says what next).
const box = /** @type {HTMLElement | null} */ (document.querySelector("[data-countdown]"));
if (box) {
  const end = performance.now() + Number(box.dataset.countdown) * 1000;
  const out = box.querySelector("[data-countdown-value]");
  const tick = () => {
    const left = Math.max(0, Math.ceil((end - performance.now()) / 1000));
    out.textContent = `${Math.floor(left / 60)}:${String(left % 60).padStart(2, "0")}`;
    if (left <= 0) {
      // the server may see the limit a moment later than this clock: ask again in a second
      setTimeout(() => window.location.assign(box.dataset.countdownUrl), 1000);
      return;
    }
    setTimeout(tick, 250);
  };
  tick();
}
