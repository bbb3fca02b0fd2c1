// No lost work, in the page: read-only when another editor has the shot, the offer to recover unsaved
// changes, the shot file or a drawing changed on disk, "save anyway?", and the questions the editor asks.
// The server decides (see editor/safety.py); this shows what it says and asks the user where it must.
import { ApiError, get, send } from "./api.js";

const $ = (sel) => document.querySelector(sel);
const POLL_MS = 2000;

let hooks = null; // {applyState, refresh(state?), status(text, kind), fail(err), isDirty()}
let dismissedChange = false; // "Keep mine" pressed for the present change of the shot file
let offered = false; // the recovery dialog is up (or was answered)
let shotName = "the shot";

function setup() {
  if ($("#safety-banner")) return;
  const css = document.createElement("link");
  css.rel = "stylesheet";
  css.href = "/static/recovery.css";
  document.head.append(css);
  const banner = document.createElement("div");
  banner.id = "safety-banner";
  banner.hidden = true;
  banner.innerHTML = '<span class="text"></span><span class="actions"></span>';
  document.body.append(banner);
  const badge = document.createElement("span");
  badge.id = "read-only-badge";
  badge.textContent = "read-only";
  badge.hidden = true;
  $("#dirty").after(badge);
  const dialog = document.createElement("dialog");
  dialog.id = "ask";
  dialog.innerHTML = '<h3></h3><p class="text"></p><p class="note"></p><div class="choices"></div>';
  document.body.append(dialog);
}

// Ask a question in a modal dialog; resolves with the value of the chosen button (Esc: the last one's).
export function ask(title, text, choices, note = "") {
  setup();
  const dialog = $("#ask");
  dialog.querySelector("h3").textContent = title;
  dialog.querySelector(".text").textContent = text;
  dialog.querySelector(".note").textContent = note;
  dialog.querySelector(".note").hidden = !note;
  const box = dialog.querySelector(".choices");
  box.replaceChildren();
  return new Promise((resolve) => {
    const done = (value) => {
      dialog.onclose = null;
      dialog.close();
      resolve(value);
    };
    for (const c of choices) {
      const b = document.createElement("button");
      b.textContent = c.label;
      b.dataset.value = c.value;
      if (c.kind) b.className = c.kind;
      b.addEventListener("click", () => done(c.value));
      box.append(b);
    }
    dialog.onclose = () => resolve(choices[choices.length - 1].value);
    dialog.showModal();
    box.querySelector("button.primary, button").focus();
  });
}

function banner(text, actions = [], kind = "") {
  setup();
  const el = $("#safety-banner");
  el.hidden = !text;
  el.className = kind;
  el.querySelector(".text").textContent = text || "";
  const box = el.querySelector(".actions");
  box.replaceChildren();
  for (const a of actions) {
    const b = document.createElement("button");
    b.textContent = a.label;
    b.dataset.action = a.id;
    b.addEventListener("click", a.run);
    box.append(b);
  }
  const bar = $("#topbar").getBoundingClientRect();
  el.style.top = `${bar.bottom + 6}px`;
}

function showReadOnly(reason) {
  document.body.classList.toggle("read-only", !!reason);
  $("#read-only-badge").hidden = !reason;
  if (reason) banner(reason.charAt(0).toUpperCase() + reason.slice(1) + ".", [], "read-only");
}

// ------------------------------------------------------------------------------------------ the shot file

async function reload() {
  if (hooks.isDirty()) {
    const c = await ask("Reload the shot from disk?", "Your unsaved changes are replaced by the version on disk.",
      [{ label: "Reload, discard my changes", value: "reload", kind: "danger" }, { label: "Cancel", value: "cancel" }],
      "Undo brings your changes back.");
    if (c !== "reload") return;
  }
  try {
    const s = await send("POST", "/api/reload", { discard: true });
    dismissedChange = false;
    banner("");
    await hooks.refresh(s);
    hooks.status(`Re-read ${s.name} from disk.`, "ok");
  } catch (err) {
    hooks.fail(err);
  }
}

function offerReload(name) {
  if (dismissedChange) return;
  const keep = () => {
    dismissedChange = true;
    banner("");
    hooks.status(`Kept your version; saving asks before it replaces ${name} on disk.`);
  };
  banner(`${name} changed on disk (another program saved it).`,
    [{ id: "reload", label: "Reload", run: reload }, { id: "keep", label: "Keep mine", run: keep }], "changed");
}

// Save (Ctrl+S): when the file changed on disk since, ask before replacing it. Resolves with the answer or null.
export async function saveChecked() {
  try {
    return await send("POST", "/api/save");
  } catch (err) {
    if (!(err instanceof ApiError) || err.status !== 409) throw err;
    const name = shotName;
    const c = await ask(`${name} changed on disk`, "Another program saved the shot since the editor read it.",
      [{ label: "Save anyway (replace it)", value: "save", kind: "danger" },
        { label: "Reload it instead", value: "reload" }, { label: "Cancel", value: "cancel" }]);
    if (c === "save") {
      dismissedChange = false;
      banner("");
      return send("POST", "/api/save?force=true");
    }
    if (c === "reload") await reload();
    return null;
  }
}

// ------------------------------------------------------------------------------------------ recovery

async function offerRecovery(offer) {
  if (offered) return;
  offered = true;
  const what = `${offer.examples} drawing frame${offer.examples === 1 ? "" : "s"}` +
    (offer.drawings ? `, ${offer.drawings} drawing${offer.drawings === 1 ? "" : "s"} not saved yet` : "");
  const note = offer.shot_changed_since
    ? "The shot file was saved after that; recovering replaces that version when you save."
    : "Recovering is one step: Undo goes back to the saved shot.";
  for (;;) {
    const c = await ask(`Recover unsaved changes from ${offer.time}?`,
      `The editor stopped before they were saved (then: ${what}).`,
      [{ label: "Recover", value: "recover", kind: "primary" }, { label: "Discard", value: "discard", kind: "danger" }],
      note);
    if (c === "discard") {
      const sure = await ask("Discard the unsaved changes?", `The changes from ${offer.time} are deleted for good.`,
        [{ label: "Delete them", value: "delete", kind: "danger" }, { label: "Back", value: "back" }]);
      if (sure !== "delete") continue;
    }
    try {
      const s = await send("POST", "/api/recovery", { action: c === "recover" ? "recover" : "discard" });
      await hooks.refresh(s);
      hooks.status(c === "recover"
        ? `Recovered the unsaved changes from ${offer.time}. Press Save to keep them.`
        : `Discarded the unsaved changes from ${offer.time}.`, "ok");
    } catch (err) {
      hooks.fail(err);
    }
    return;
  }
}

// ------------------------------------------------------------------------------------------ what the server saw

async function handle(disk, state) {
  showReadOnly(disk.read_only);
  if (disk.took_over) {
    banner("");
    await hooks.refresh();
    hooks.status("The other editor has closed: you can edit this shot now.", "ok");
  }
  if (disk.recovery) offerRecovery(disk.recovery);
  if (disk.reloaded) {
    if (!state) await hooks.refresh();
    hooks.status(`Re-read the shot: it changed on disk.`, "ok");
  }
  if (disk.shot_changed && !disk.read_only) offerReload(shotName);
  else if (!disk.shot_changed) {
    dismissedChange = false;
    if (!disk.read_only && $("#safety-banner").className === "changed") banner("");
  }
  if (disk.drawings && disk.drawings.length) {
    await hooks.refresh();
    const bad = disk.drawings.filter((d) => d.problem);
    const names = disk.drawings.map((d) => `${d.drawing.split("/").pop()} (frame ${d.frame})`).join(", ");
    if (bad.length) {
      hooks.status(`${bad[0].drawing.split("/").pop()} changed on disk, but ${bad[0].problem}; ` +
        "save it again at the size of the downloaded frame.", "error");
    } else {
      hooks.status(`Reloaded ${names}: saved again on disk. Check its anchors.`, "ok");
    }
  }
}

// The page opened: the server re-reads a changed shot file if nothing is unsaved. Resolves with the state
// (its "disk": what the server found; give it to startWatching once the page shows the shot).
export async function pageOpened(h) {
  hooks = h;
  setup();
  const s = await send("POST", "/api/opened");
  shotName = s.name;
  return s;
}

// Show what the server found at the opening (read-only, a recovery to offer, ...), then ask it every 2 s.
export function startWatching(first) {
  let busy = false;
  if (first) handle(first, true).catch(hooks.fail);
  setInterval(async () => {
    if (busy || document.hidden) return;
    busy = true;
    try {
      await handle(await get("/api/disk"));
    } catch {
      // the server is stopped or busy: the next poll tries again
    } finally {
      busy = false;
    }
  }, POLL_MS);
}
