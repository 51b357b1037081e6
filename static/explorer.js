// The page around the viser explorer: embeds the viser client (served from this origin at /viser/,
// with the key guard of /static/viser_keys.js), shows the model card and lists the Rerun
// recordings with download links. Everything comes from /api. At widths of at least 1400 px the
// page starts in the lecture layout: one header line, the model card and recordings folded away
// (the button in the header unfolds them), the explorer the whole window.
"use strict";

async function getJSON(url) {
  const r = await fetch(url);
  if (!r.ok) throw new Error(`${url}: HTTP ${r.status}`);
  return r.json();
}

function text(el, s) { el.textContent = s; return el; }

async function showViewer() {
  const status = document.getElementById("viser-status");
  try {
    const health = await getJSON("/api/health");
    const host = window.location.hostname || "127.0.0.1";
    const src = `/viser/?websocket=ws://${host}:${health.viser_port}`;
    document.getElementById("viser").src = src;
    text(status, `explorer served by viser on port ${health.viser_port}; each tab is its own session`);
  } catch (e) {
    text(status, `cannot reach the server: ${e.message}`);
  }
}

async function showModel() {
  const dl = document.getElementById("model-card");
  try {
    const card = await getJSON("/api/model");
    dl.replaceChildren();
    const rows = [
      ["model", card.model],
      ["system", card.system],
      ["latent size", card.latent_dim],
      ["context / horizon", `${card.context_len} / ${card.horizon} steps`],
      ["dt", `${card.dt} s`],
      ["trained", card.trained || "–"],
      ["validation RMSE", card.val_rmse != null ? card.val_rmse.toFixed(3) + " (normalised, 30 steps)" : "–"],
      ["checkpoint", card.path],
    ];
    for (const [k, v] of rows) {
      dl.append(text(document.createElement("dt"), k), text(document.createElement("dd"), String(v)));
    }
  } catch (e) {
    dl.replaceChildren(text(document.createElement("dt"), `model card unavailable: ${e.message}`));
  }
}

async function showRecordings() {
  const ul = document.getElementById("recordings");
  try {
    const data = await getJSON("/api/recordings");
    ul.replaceChildren();
    if (!data.enabled) {
      ul.append(text(document.createElement("li"), "recording is off (serve --recordings DIR turns it on)"));
      return;
    }
    if (data.recordings.length === 0) {
      ul.append(text(document.createElement("li"), "no recordings yet"));
    }
    for (const rec of data.recordings) {
      const li = document.createElement("li");
      const a = document.createElement("a");
      a.href = rec.url;
      a.download = rec.name;
      text(a, rec.name);
      li.append(a, ` (${(rec.size_bytes / 1024).toFixed(0)} KiB${rec.active ? ", recording" : ""})`);
      ul.append(li);
    }
  } catch (e) {
    ul.replaceChildren(text(document.createElement("li"), `cannot list recordings: ${e.message}`));
  }
}

const LECTURE_MIN_WIDTH = 1400;

function setSide(open) {
  document.body.classList.toggle("side-folded", !open);
  document.getElementById("toggle-side").setAttribute("aria-expanded", String(open));
}

if (window.innerWidth >= LECTURE_MIN_WIDTH) {
  document.body.classList.add("lecture");
  setSide(false);
}
document.getElementById("toggle-side").addEventListener("click", () =>
  setSide(document.body.classList.contains("side-folded")));
document.getElementById("refresh-recordings").addEventListener("click", showRecordings);
showViewer();
showModel();
showRecordings();
setInterval(showRecordings, 10000);
