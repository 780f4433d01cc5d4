// The console's export and report links: each starts a job on the server, shows its progress
// beside the link (polled every half second) and, once it is made, fetches the zip or opens the
// report. Without this script the links still work (the server answers when it is done).
const csrf = /** @type {HTMLElement | null} */ (document.querySelector("[data-data-jobs]"))?.dataset.csrf ?? "";
const wait = (ms) => new Promise((done) => setTimeout(done, ms));

function progressText(job) {
  if (job.state === "queued") return "waiting for the job before it…";
  if (job.file && job.total) return `${job.step}: ${job.done} of ${job.total} rows (${Math.round((100 * job.done) / job.total)}%)`;
  if (job.file) return `${job.step}: ${job.done} rows (${job.files_done} files written)`;
  return `${job.step}…`;
}

async function errorText(response) {
  try {
    const body = await response.json();
    return body.detail ?? body.error ?? `error ${response.status}`;
  } catch {
    return response.status === 503
      ? "the server cannot read the database now; try again in a minute"
      : `error ${response.status}`;
  }
}

async function run(link) {
  const status = link.parentElement.querySelector(`[data-job-status="${link.dataset.job}"]`);
  const show = (text, state) => {
    status.textContent = text;
    status.dataset.state = state;
  };
  link.setAttribute("aria-disabled", "true");
  show("starting…", "running");
  try {
    const form = new FormData();
    form.set("kind", link.dataset.job);
    form.set("study", link.dataset.jobStudy);
    let response = await fetch("/console/data-jobs", { method: "POST", body: form, headers: { "X-CSRF-Token": csrf } });
    if (!response.ok) return show(await errorText(response), "failed");
    let job = await response.json();
    while (job.state === "queued" || job.state === "running") {
      show(progressText(job), "running");
      await wait(500);
      response = await fetch(job.url, { headers: { Accept: "application/json" } });
      if (!response.ok) return show(await errorText(response), "failed");
      job = await response.json();
    }
    if (job.state === "failed") return show(job.error, "failed");
    show(job.kind === "export" ? "made: downloading" : "made: opening the report", "done");
    window.location.assign(job.result);
  } catch (error) {
    show(`the server did not answer (${error instanceof Error ? error.message : error}); try again`, "failed");
  } finally {
    link.removeAttribute("aria-disabled");
  }
}

for (const link of /** @type {NodeListOf<HTMLAnchorElement>} */ (document.querySelectorAll("a[data-job]"))) {
  link.addEventListener("click", (event) => {
    if (event.ctrlKey || event.metaKey || event.shiftKey || link.getAttribute("aria-disabled")) return;
    event.preventDefault();
    run(link);
  });
}
