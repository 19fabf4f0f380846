// DOM helpers: elements are built with createElement and textContent only (user text is never HTML).

export function el(tag, attrs = {}, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (v === undefined || v === null || v === false) continue;
    if (k === "class") e.className = v;
    else if (k === "text") e.textContent = v;
    else if (k.startsWith("on") && typeof v === "function") e.addEventListener(k.slice(2), v);
    else if (k === "dataset") Object.assign(e.dataset, v);
    else e.setAttribute(k, v === true ? "" : String(v));
  }
  for (const c of children) {
    if (c === null || c === undefined || c === false) continue;
    e.append(typeof c === "string" ? document.createTextNode(c) : c);
  }
  return e;
}

export function clear(node) {
  while (node.firstChild) node.removeChild(node.firstChild);
  return node;
}

// A link only to http(s) addresses (museum files name them; nothing else may become a href).
export function safeLink(url, text) {
  let u = null;
  try { u = new URL(url, location.href); } catch { u = null; }
  if (!u || (u.protocol !== "https:" && u.protocol !== "http:")) return el("span", { text: text || url });
  return el("a", { href: u.href, target: "_blank", rel: "noopener noreferrer", text: text || u.hostname + u.pathname });
}

export const $ = (id) => document.getElementById(id);
