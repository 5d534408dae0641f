// Central's page for researchers and admins: log in, see the studies one belongs to with the
// records received per site, the pooled classification and DTR reports over the ticked sites,
// and the pooled exports. Everything comes from central's own API (/api/v1); the session is
// the HttpOnly cookie, and writes (logout) carry the CSRF token the login returned.
"use strict";

const api = "/api/v1";
let csrf = null;

const $ = (id) => document.getElementById(id);
const text = (el, s) => { el.textContent = s; return el; };
const pct = (v) => (v === null || v === undefined ? "—" : `${v.toFixed(1)} %`);

function status(msg) { text($("status"), msg || ""); }

async function call(path, options = {}) {
  const headers = { Accept: "application/json", ...(options.headers || {}) };
  if (options.body !== undefined) headers["Content-Type"] = "application/json";
  if (csrf && options.method && options.method !== "GET") headers["X-CSRF-Token"] = csrf;
  const r = await fetch(api + path, { credentials: "same-origin", ...options, headers });
  const body = r.headers.get("content-type")?.includes("json") ? await r.json() : null;
  if (!r.ok) {
    const e = body && body.error ? body.error : { code: String(r.status), message: r.statusText };
    const err = new Error(e.field ? `${e.message} (${e.field})` : e.message);
    err.status = r.status;
    throw err;
  }
  return body;
}

function showLogin() {
  $("who").hidden = true;
  $("studies").hidden = true;
  $("login").hidden = false;
  $("email").focus();
}

async function showStudies(me) {
  csrf = me.csrf_token;
  $("login").hidden = true;
  $("who").hidden = false;
  text($("who-name"), `${me.name} (${me.role})`);
  status("Loading your studies…");
  const studies = await call("/studies");
  const list = $("study-list");
  list.replaceChildren();
  $("no-studies").hidden = studies.length > 0;
  $("studies").hidden = false;
  for (const s of studies) list.append(studyCard(s));
  status("");
}

function cell(row, value, numeric) {
  const td = document.createElement("td");
  if (numeric) td.className = "num";
  text(td, value === null || value === undefined ? "—" : String(value));
  row.append(td);
  return td;
}

function studyCard(s) {
  const card = $("study-card").content.firstElementChild.cloneNode(true);
  text(card.querySelector(".code"), s.code);
  text(card.querySelector(".title"), s.title);
  text(card.querySelector(".gid"), s.id);
  text(card.querySelector(".withdrawal"), s.on_withdrawal === "delete" ? "deleted" : "excluded from every read");
  card.dataset.study = s.id;
  const tbody = card.querySelector("tbody");
  for (const site of s.sites) {
    const tr = document.createElement("tr");
    tr.dataset.site = site.site;
    const pool = document.createElement("td");
    const box = document.createElement("input");
    box.type = "checkbox";
    box.checked = true;
    box.value = site.site;
    box.setAttribute("aria-label", `pool ${site.site}`);
    box.addEventListener("change", () => refresh(card, s));
    pool.append(box);
    tr.append(pool);
    const th = document.createElement("th");
    th.scope = "row";
    text(th, site.site);
    tr.append(th);
    cell(tr, site.participants, true);
    cell(tr, site.withdrawn, true);
    cell(tr, site.trials, true);
    cell(tr, site.judgments, true);
    cell(tr, site.responses, true);
    cell(tr, site.last_received_at ? new Date(site.last_received_at).toLocaleString() : "never");
    tbody.append(tr);
  }
  refresh(card, s);
  return card;
}

function ticked(card) {
  return [...card.querySelectorAll("tbody input[type=checkbox]")].filter((b) => b.checked).map((b) => b.value);
}

async function refresh(card, s) {
  const sites = ticked(card);
  const q = sites.length === s.sites.length ? "" : `?site=${encodeURIComponent(sites.join(","))}`;
  for (const a of card.querySelectorAll(".exports a")) {
    a.href = `${api}/studies/${s.id}/export/${a.dataset.file}${q}`;
  }
  const cls = card.querySelector(".classification .body");
  const dtr = card.querySelector(".reflex .body");
  if (sites.length === 0) {
    text(cls, "Tick at least one site.");
    text(dtr, "Tick at least one site.");
    return;
  }
  try {
    const [c, r] = await Promise.all([
      call(`/studies/${s.id}/analytics/classification${q}`),
      call(`/studies/${s.id}/analytics/reflex${q}`),
    ]);
    cls.replaceChildren(classificationTable(c.pooled));
    dtr.replaceChildren(reflexTable(r.pooled));
  } catch (e) {
    if (e.status === 401) return showLogin();
    text(cls, `Could not read the report: ${e.message}`);
    text(dtr, "");
  }
}

function table(caption, head, rows) {
  const t = document.createElement("table");
  text(t.createCaption(), caption);
  const hr = t.createTHead().insertRow();
  for (const h of head) {
    const th = document.createElement("th");
    th.scope = "col";
    text(th, h);
    hr.append(th);
  }
  const body = t.createTBody();
  for (const r of rows) {
    const tr = body.insertRow();
    r.forEach((v, i) => cell(tr, v, i > 0));
  }
  return t;
}

function classificationTable(p) {
  return table(
    `${p.items} items of ${p.participants} participants: ${pct(p.classified_pct)} classified, ${pct(p.exact_pct)} exact`,
    ["Behaviour", "Items", "Classified", "Severity agreed"],
    p.per_behavior.map((b) => [b.behavior.replace(/_/g, " "), b.items, pct(b.classified_pct), pct(b.severity_agreement_pct)]),
  );
}

function reflexTable(p) {
  return table(
    `${p.participants} participants`,
    ["Level", "Items", "Agreement", "Mean ± SD over participants"],
    p.levels.map((l) => [
      l.level,
      l.items,
      pct(l.agreement_pct),
      l.over_participants.mean === null ? "—"
        : `${l.over_participants.mean.toFixed(1)} ± ${l.over_participants.sd === null ? "—" : l.over_participants.sd.toFixed(1)} %`,
    ]),
  );
}

async function start() {
  $("login").addEventListener("submit", async (ev) => {
    ev.preventDefault();
    text($("login-error"), "");
    try {
      const me = await call("/auth/login", {
        method: "POST",
        body: JSON.stringify({ email: $("email").value, password: $("password").value }),
      });
      $("password").value = "";
      await showStudies(me);
    } catch (e) {
      text($("login-error"), e.status === 429 ? `Too many failed logins: ${e.message}` : e.message);
    }
  });
  $("logout").addEventListener("click", async () => {
    try { await call("/auth/logout", { method: "POST" }); } catch (_) { /* the session is gone either way */ }
    csrf = null;
    showLogin();
  });
  try {
    await showStudies(await call("/auth/me"));
  } catch (e) {
    status(e.status === 401 ? "" : `Central did not answer: ${e.message}`);
    showLogin();
  }
}

start();
