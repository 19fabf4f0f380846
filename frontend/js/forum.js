// The forum (§5.2's fourth purpose): posts and replies, every field shown as text.
import { api } from "./client.js";
import { $, clear, el } from "./dom.js";

function when(t) { return new Date(t * 1000).toLocaleString(); }

function postView(p, reply) {
  const box = el("div", { class: "post", dataset: { id: p.post_id } },
    el("div", { class: "meta", text: `${p.author || "anonymous"} · ${when(p.t)}` }),
    p.title ? el("h3", { class: "title", text: p.title }) : null,
    el("div", { class: "body", text: p.text }));
  if (reply) {
    const rs = el("div", { class: "replies" });
    for (const r of p.replies || []) rs.append(postView(r, false));
    const txt = el("input", { maxlength: "2000", placeholder: "reply", class: "reply-text" });
    const btn = el("button", { type: "button", text: "Reply", onclick: async () => {
      if (!txt.value.trim()) return;
      try { await api.post("/api/forum", { author: $("f-author").value, text: txt.value, parent: p.post_id }); await load(); }
      catch (e) { $("f-msg").textContent = e.message; }
    } });
    box.append(rs, el("div", { class: "row" }, txt, btn));
  }
  return box;
}

async function load() {
  const r = await api.get("/api/forum");
  const root = clear($("threads"));
  if (!r.threads.length) root.append(el("p", { class: "muted", text: "No posts yet." }));
  for (const p of r.threads) root.append(postView(p, true));
}

$("compose").addEventListener("submit", async (ev) => {
  ev.preventDefault();
  try {
    await api.post("/api/forum", { author: $("f-author").value, title: $("f-title").value, text: $("f-text").value });
    $("f-text").value = ""; $("f-title").value = ""; $("f-msg").textContent = "posted";
    await load();
  } catch (e) { $("f-msg").textContent = e.status === 429 ? "Slowly, please." : `Not posted: ${e.message}`; }
});
load();
setInterval(load, 15000);
