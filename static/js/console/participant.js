// The console's participant page: a trust plot per robot for each finished trial.
import { TrustPlot, repairTimes } from "/static/js/console/plots.js";
import { SERVER } from "/static/js/server.js";
for (const box of /** @type {NodeListOf<HTMLElement>} */ (document.querySelectorAll("[data-finished]"))) {
  const token = box.dataset.finished;
  const trial = await (await fetch(`/console/api/trials/${encodeURIComponent(token)}`)).json();
  for (const robot of SERVER.robots) {
    const plot = new TrustPlot(box.querySelector(`[data-plot-box="${robot}"]`), robot, { width: 480, height: 180, timeLimit: trial.time });
    plot.set({ windows: trial.windows, autonomy: trial.autonomy, repairs: repairTimes(trial.messages, robot) });
  }
}
