// What the pages' scripts find on `window` besides the DOM (type declarations for the type
// check only; the browser never loads this file).
// uPlot: the console's pages load it from static/vendor/uplot as a classic script, so it is a
// global (its npm package's types, of the same version, declare it; allowUmdGlobalAccess).
/// <reference types="uplot" />

declare global {
  interface Window {
    /** The participant's page app (static/js/app.js), for the browser tests. */
    sartrust?: unknown;
    /** The map's last layout (static/js/map.js), for the browser tests. */
    __mapLayout?: unknown;
    /** The console's replay viewer (static/js/console/replay.js), for the browser tests. */
    __replay?: unknown;
    /** The interaction recorder of a study page (static/js/interaction.js), for the browser tests. */
    sartrustInteractions?: unknown;
  }
}

export {};
