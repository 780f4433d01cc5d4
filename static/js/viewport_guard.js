// The study's smallest window (the protocol's admission.min_viewport, on #play's data-min-width
// and data-min-height): while the window is smaller, the game is paused behind a message. The
// page closes its link to the game, so the server pauses the game as for any disconnection
// (and its disconnect policy applies); once the window fits again the page reconnects and the
// game goes on.

export function guardViewport(root, app) {
  const minWidth = Number(root.dataset.minWidth || 0);
  const minHeight = Number(root.dataset.minHeight || 0);
  const cover = document.getElementById("too-small");
  if (!minWidth || !minHeight || !cover) return null;
  let suspended = false;
  const check = () => {
    const small = window.innerWidth < minWidth || window.innerHeight < minHeight;
    cover.hidden = !small;
    root.dataset.tooSmall = small ? "true" : "false";
    if (small && !suspended && !app.ended) {
      suspended = true;
      app.link.suspend();
      /** @type {HTMLElement} */ (cover.querySelector("[role=alertdialog]")).focus();
    } else if (!small && suspended) {
      suspended = false;
      app.link.resume();
    }
  };
  window.addEventListener("resize", check);
  check();
  return { check, get suspended() { return suspended; } };
}
