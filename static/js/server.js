// What the server decides and the page's scripts need to know (app/web/client.py): the
// protocol's version and final close codes, the shelter's and the human's names, the robots,
// the command types, trial statuses and the result screen's outcome texts. The server puts them
// on <body data-server='…'> (JSON, as the page's other settings: no inline script, which the
// page's CSP forbids), so no script holds a copy of a server constant. Outside a page (the
// client's unit tests under node) they come from globalThis.sartrustServer.

/** @typedef {import("../../types/wire").ServerValues} ServerValues */

/** @returns {ServerValues} */
function read() {
  const body = typeof document === "undefined" ? null : document.body;
  const raw = body ? body.dataset.server : undefined;
  if (raw) return JSON.parse(raw);
  const given = /** @type {{ sartrustServer?: ServerValues }} */ (globalThis).sartrustServer;
  if (given) return given;
  throw new Error("the page has no data-server values (templates/base.html)");
}

/** @type {Readonly<ServerValues>} */
export const SERVER = Object.freeze(read());
