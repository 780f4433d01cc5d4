// The live monitor of one study: counts, counterbalancing and the participants table, pushed
// by the server once a second (server-sent events), with filters and sort kept across updates.

const root = /** @type {HTMLElement} */ (document.querySelector("[data-study-id]"));
const studyId = root.dataset.studyId;
const tbody = document.querySelector("[data-participants] tbody");
const ordersBody = document.querySelector("[data-orders] tbody");
const filterStatus = /** @type {HTMLSelectElement} */ (document.querySelector("[data-filter-status]"));
const filterText = /** @type {HTMLInputElement} */ (document.querySelector("[data-filter-text]"));
const filterConnected = /** @type {HTMLInputElement} */ (document.querySelector("[data-filter-connected]"));
const updated = document.querySelector("[data-updated]");

let snapshot = null;
let sortKey = "code";
let sortDir = 1;

function duration(s) {
  if (s === null || s === undefined) return "–";
  if (s < 60) return `${Math.round(s)} s`;
  if (s < 3600) return `${Math.floor(s / 60)} min ${Math.round(s % 60)} s`;
  return `${Math.floor(s / 3600)} h ${Math.floor((s % 3600) / 60)} min`;
}

function cell(tr, text, attrs = {}) {
  const td = document.createElement("td");
  td.textContent = text;
  for (const [k, v] of Object.entries(attrs)) td.setAttribute(k, v);
  tr.appendChild(td);
  return td;
}

function link(td, href, text) {
  td.textContent = "";
  const a = document.createElement("a");
  a.href = href;
  a.textContent = text;
  td.appendChild(a);
}

function visible(p) {
  if (filterStatus.value && p.status !== filterStatus.value) return false;
  if (filterConnected.checked && !p.connected) return false;
  const q = filterText.value.trim().toLowerCase();
  if (q) {
    const hay = `${p.code} ${p.prolific_pid || ""} ${p.page} ${p.order}`.toLowerCase();
    if (!hay.includes(q)) return false;
  }
  return true;
}

function compare(a, b) {
  const x = a[sortKey];
  const y = b[sortKey];
  if (x === y) return a.code < b.code ? -1 : 1;
  if (x === null || x === undefined) return 1;
  if (y === null || y === undefined) return -1;
  return (x < y ? -1 : 1) * sortDir;
}

function render() {
  if (!snapshot) return;
  for (const [status, n] of Object.entries(snapshot.counts)) {
    const box = document.querySelector(`[data-count="${status}"] b`);
    if (box) box.textContent = n;
  }
  for (const [name, n] of Object.entries(snapshot.outcomes || {})) {
    const box = document.querySelector(`[data-outcome-count="${name}"]`);
    if (box) box.textContent = n;
  }
  if (snapshot.study) {
    const target = document.querySelector('[data-count="target"] b');
    target.textContent = snapshot.study.target_completers ?? "—";
    const pill = document.querySelector("[data-study-status]");
    pill.textContent = snapshot.study.status;
    pill.className = `pill ${snapshot.study.status}`;
  }
  ordersBody.replaceChildren();
  for (const o of snapshot.orders) {
    const tr = document.createElement("tr");
    cell(tr, o.row + 1);
    cell(tr, o.order.join(" → "));
    cell(tr, o.completed, { "data-order-completed": o.row });
    cell(tr, o.active);
    ordersBody.appendChild(tr);
  }
  const rows = snapshot.participants.filter(visible).sort(compare);
  const fragment = document.createDocumentFragment();
  for (const p of rows) {
    const tr = document.createElement("tr");
    tr.dataset.code = p.code;
    tr.dataset.status = p.status;
    link(cell(tr, ""), `/console/participants/${encodeURIComponent(p.code)}`, p.code.slice(0, 10));
    cell(tr, p.prolific_pid || "–");
    cell(tr, p.order);
    cell(tr, p.status + (p.excluded && p.status !== "excluded" ? " (flagged)" : ""));
    cell(tr, p.outcome ? p.outcome + (p.outcome_code ? ` (${p.outcome_code})` : "") : "–", { "data-outcome": p.outcome || "" });
    cell(tr, p.page, { "data-page": p.page });
    cell(tr, duration(p.on_page_s));
    const conn = cell(tr, p.connected ? "yes" : "no");
    conn.className = p.connected ? "connected" : "";
    cell(tr, p.trials_played);
    cell(tr, p.successes);
    cell(tr, duration(p.hidden_s), { "data-hidden-s": p.hidden_s });
    cell(tr, p.blurs, { "data-blurs": p.blurs });
    cell(tr, p.rtt_ms === null || p.rtt_ms === undefined ? "–" : `${p.rtt_ms} ms`);
    const trial = cell(tr, "");
    if (p.trial) link(trial, `/console/trials/${encodeURIComponent(p.trial)}`, `watch (${p.trial_status})`);
    fragment.appendChild(tr);
  }
  tbody.replaceChildren(fragment);
  updated.textContent = `${rows.length} of ${snapshot.total} shown · updated ${snapshot.at.slice(11, 19)} UTC`;
  document.body.dataset.monitorUpdates = String(Number(document.body.dataset.monitorUpdates || 0) + 1);
}

for (const th of /** @type {NodeListOf<HTMLElement>} */ (document.querySelectorAll("[data-sort]"))) {
  th.addEventListener("click", () => {
    const key = th.dataset.sort;
    sortDir = key === sortKey ? -sortDir : 1;
    sortKey = key;
    for (const other of document.querySelectorAll("[data-sort]")) other.removeAttribute("aria-sort");
    th.setAttribute("aria-sort", sortDir > 0 ? "ascending" : "descending");
    render();
  });
}
for (const el of [filterStatus, filterText, filterConnected]) el.addEventListener("input", render);

const source = new EventSource(`/console/api/studies/${studyId}/events`);
source.onmessage = (event) => {
  snapshot = JSON.parse(event.data);
  if (snapshot.error) {
    updated.textContent = `update failed: ${snapshot.error}`;
    return;
  }
  render();
};
source.onerror = () => {
  updated.textContent = "connection lost; retrying…";
};
