// Keyboard shortcuts: digits walk (0 the shelter), Shift+digit sends the selected robot there,
// S/T/X the sub-tasks, Q or ? Status?, G Go!, R and B cycle robot and building, Y resends.

import { _ } from "./i18n.js";
import { SHELTER } from "./labels.js";

export function bindKeys(app) {
  document.addEventListener("keydown", (e) => {
    if (e.ctrlKey || e.metaKey || e.altKey || app.ended) return;
    if (e.target instanceof HTMLInputElement || e.target instanceof HTMLTextAreaElement) return;
    const digit = /^Digit(\d)$/.exec(e.code) || /^Numpad(\d)$/.exec(e.code);
    const key = e.key.toLowerCase();
    const exists = (n) => app.view && app.view.buildings.some((b) => b.id === n);
    let handled = true;
    if (digit) {
      const n = Number(digit[1]);
      if (e.shiftKey && n > 0) {
        if (exists(n)) {
          app.controls.selectBuilding(n);
          app.instruct();
        }
      } else if (n === 0) app.move(SHELTER);
      else if (exists(n)) app.move(n);
    } else if (key === "s") app.act("search");
    else if (key === "t") app.act("treat");
    else if (key === "x") app.act("shut_gas");
    else if (key === "q" || e.key === "?") app.inquire();
    else if (key === "g") app.instruct();
    else if (key === "r") app.say("cmd-feedback", _("Robot {robot} selected", { robot: app.controls.cycleRobot() }), "info");
    else if (key === "b") app.controls.cycleBuilding();
    else if (key === "y") {
      if (app.log.lastResend) app.resend(app.log.lastResend);
    } else handled = false;
    if (handled) e.preventDefault();
  });
}
