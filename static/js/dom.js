// Typed look-ups of the page's elements. The templates hold every element a script names, so a
// missing one (or one of another kind) is a bug, reported at once rather than as a later
// "cannot read properties of null".

/**
 * The element with `id`, which must be a `type` (HTMLSelectElement, HTMLCanvasElement, ...).
 * @template {Element} T
 * @param {string} id
 * @param {{ new (): T, prototype: T }} type
 * @returns {T}
 */
export function byId(id, type) {
  const el = document.getElementById(id);
  if (!(el instanceof type)) throw new Error(`#${id}: not a ${type.name} on this page`);
  return el;
}

/**
 * The first element under `root` matching `selector`, which must be a `type`.
 * @template {Element} T
 * @param {ParentNode} root
 * @param {string} selector
 * @param {{ new (): T, prototype: T }} type
 * @returns {T}
 */
export function query(root, selector, type) {
  const el = root.querySelector(selector);
  if (!(el instanceof type)) throw new Error(`${selector}: not a ${type.name} on this page`);
  return el;
}

/**
 * The element with `id` as a plain HTMLElement (any kind).
 * @param {string} id
 * @returns {HTMLElement}
 */
export const $ = (id) => byId(id, HTMLElement);
