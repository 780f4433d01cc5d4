// The page's words in the study's language. The server puts the translations of the game's
// texts into the page as JSON in a data attribute (data-i18n-strings, as the page's other
// settings: no inline script, which the page's CSP forbids), keyed by the English text. _() looks
// one of the scripts' texts up and fills in its {fields}; said() does the same for a text the
// server sent in English (a rule's reason, such as "Building 3 has already been searched."),
// by the English template it was made from. N_() marks a text for the catalog where it is
// written and returns it unchanged (a pure module's English word, shown later through said()).
// Without the block (an English page) every text is shown as written.

let STRINGS = null;
let TEMPLATES = null;

function strings() {
  if (STRINGS === null) {
    STRINGS = {};
    const el = typeof document === "undefined" ? null : /** @type {HTMLElement | null} */ (document.querySelector("[data-i18n-strings]"));
    if (el) {
      try {
        STRINGS = JSON.parse(el.dataset.i18nStrings) || {};
      } catch {
        STRINGS = {};
      }
    }
  }
  return STRINGS;
}

function fill(text, fields) {
  return text.replace(/\{(\w+)\}/g, (whole, name) => (name in fields ? String(fields[name]) : whole));
}

/** `text` as it is, marked for the catalog: it is shown through said(). */
export function N_(text) {
  return text;
}

/** `text` in the page's language, with its {fields} filled in. */
export function _(text, fields = {}) {
  const found = strings()[text];
  return fill(typeof found === "string" && found ? found : text, fields);
}

function escape(s) {
  return s.replace(/[.*+?^${}()|[\]\\]/g, "\\$&");
}

function templates() {
  if (TEMPLATES === null) {
    TEMPLATES = [];
    for (const id of Object.keys(strings())) {
      const names = [...id.matchAll(/\{(\w+)\}/g)].map((m) => m[1]);
      if (!names.length) continue;
      const pattern = id.split(/\{\w+\}/).map(escape).join("(.+?)");
      TEMPLATES.push({ id, names, re: new RegExp(`^${pattern}$`), literal: id.replace(/\{\w+\}/g, "").length });
    }
    TEMPLATES.sort((a, b) => b.literal - a.literal); // the most specific first
  }
  return TEMPLATES;
}

/** A text the server sent in English, in the page's language (as sent when not known). */
export function said(text) {
  if (typeof text !== "string" || !text) return text;
  const all = strings();
  if (typeof all[text] === "string" && all[text]) return all[text];
  for (const { id, names, re } of templates()) {
    const m = re.exec(text);
    if (m) {
      const fields = {};
      names.forEach((name, i) => {
        fields[name] = said(m[i + 1]);
      });
      return _(id, fields);
    }
  }
  return text;
}
