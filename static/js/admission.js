// The device check before consent (templates/study/admission.html): reports whether the device
// has a fine pointer or hover (a mouse or trackpad), its touch points, the window's inner size
// and the median round trip of a few requests to the server, then posts the report. The server
// decides and either shows the consent page or says which rule turned the visitor away.

const form = /** @type {HTMLFormElement | null} */ (document.querySelector("form[data-admission]"));
if (form) {
  /** @type {(name: string, value: unknown) => void} */
  const set = (name, value) => {
    /** @type {HTMLInputElement} */ (form.elements.namedItem(name)).value = String(value);
  };
  const matches = (query) => window.matchMedia(query).matches;
  const roundTrip = async (n) => {
    const samples = [];
    for (let i = 0; i < n; i += 1) {
      const started = performance.now();
      try {
        await fetch(form.dataset.pingUrl, { cache: "no-store" });
      } catch {
        continue; // a lost request is no sample
      }
      samples.push(performance.now() - started);
    }
    if (!samples.length) return "";
    samples.sort((a, b) => a - b);
    const mid = Math.floor(samples.length / 2);
    const median = samples.length % 2 ? samples[mid] : (samples[mid - 1] + samples[mid]) / 2;
    return Math.round(median);
  };
  const check = async () => {
    set("adm_fine_pointer", matches("(any-pointer: fine)") ? 1 : 0);
    set("adm_hover", matches("(any-hover: hover)") ? 1 : 0);
    set("adm_touch_points", navigator.maxTouchPoints || 0);
    set("adm_width", window.innerWidth);
    set("adm_height", window.innerHeight);
    set("adm_rtt", await roundTrip(Number(form.dataset.rttSamples || 0)));
    /** @type {HTMLButtonElement} */ (form.querySelector("[data-admission-continue]")).disabled = false;
    form.submit();
  };
  check();
}
