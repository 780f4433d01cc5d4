// The server's values (app/web/client.py) for the client's modules under node, where no page
// carries them: static/js/server.js reads globalThis.sartrustServer outside a page. The values
// are the server's own, never a copy: from SARTRUST_SERVER_VALUES (a JSON file; the pytest
// runner, tests/client/test_node.py, writes it), else from the checkout's Python.
// Import this module before any module of static/js.
import { execFileSync } from "node:child_process";
import { readFileSync } from "node:fs";
import { fileURLToPath } from "node:url";

const root = fileURLToPath(new URL("../..", import.meta.url));
const file = process.env.SARTRUST_SERVER_VALUES;
const text = file
  ? readFileSync(file, "utf8")
  : execFileSync(`${root}.venv/bin/python`, ["-c",
    "import json; from app.web.client import server_values_json; print(json.dumps(server_values_json()))"],
  { cwd: root, encoding: "utf8" });

/** @type {any} */ (globalThis).sartrustServer = JSON.parse(text);
export const SERVER_VALUES = /** @type {any} */ (globalThis).sartrustServer;
