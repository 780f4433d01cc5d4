// Entry point of the participant's page (templates/play.html).
import { resolveWsUrl } from "./connection.js";
import { PlayApp } from "./app.js";
import { guardViewport } from "./viewport_guard.js";

const root = document.getElementById("play");
const token = root.dataset.trialToken;
const raw = root.dataset.wsUrl || `/ws/trial/${encodeURIComponent(token)}`;
const app = new PlayApp(root, { wsUrl: resolveWsUrl(raw), token });
guardViewport(root, app);
