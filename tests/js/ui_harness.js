// Runs the web page's script (`/ui`) in node against a live server, with a stand-in for the
// DOM and the canvas, and prints what the page drew for one job as JSON:
// `node ui_harness.js SCRIPT.js BASE_URL JOB_ID [THEN_ID]` → {"sheet_px", "mold_px", "marks"
// (the TCP marks drawn), "mold_px_hidden" (mold pixels once the mold box is unticked), "detail"
// (the job's panel as text)}. With THEN_ID, JOB_ID is clicked and THEN_ID right after, while
// every answer about JOB_ID comes 300 ms late: what is printed is what the page shows once
// both have answered. Used by tests/service_api.rs `the_web_page_reads_the_api` where node is
// installed.
"use strict";
const [script, base, jobId, thenId] = process.argv.slice(2);
const els = {};
let image = null, arcs = 0;
const context = new Proxy(
  {
    createImageData: (w, h) => ({ width: w, height: h, data: new Uint8ClampedArray(w * h * 4) }),
    putImageData: (img) => { image = img; },
    arc: () => { arcs++; },
  },
  { get: (t, k) => (k in t ? t[k] : () => {}), set: (t, k, v) => { t[k] = v; return true; } },
);
globalThis.document = {
  getElementById: (id) => (els[id] ??= {
    id, innerHTML: "", textContent: "", value: "", checked: true, width: 900, height: 420,
    querySelectorAll: () => [], classList: { toggle() {} }, getContext: () => context,
  }),
};
globalThis.window = {};
globalThis.localStorage = { getItem: () => null, setItem() {} };
globalThis.setInterval = () => {};
const realFetch = fetch;
const late = (p) => thenId && p.includes(encodeURIComponent(jobId));
globalThis.fetch = async (p, o) => {
  const r = await realFetch(base + p, o);
  if (late(p)) await new Promise((done) => setTimeout(done, 300));
  return r;
};
const src = require("fs").readFileSync(script, "utf8");
// The page's functions, reachable from here.
eval(src + "\n;globalThis.__show = show; globalThis.__draw = drawStage;");

// Pixels of the sheet's blue (b clearly above r) and of the mold's grey.
function count() {
  let sheet = 0, mold = 0;
  const d = image.data;
  for (let i = 0; i < d.length; i += 4) {
    if (d[i + 3] === 0) continue;
    if (d[i + 2] > d[i] * 1.4) sheet++;
    else if (Math.abs(d[i] - d[i + 2]) < 0.1 * d[i]) mold++;
  }
  return [sheet, mold];
}

(async () => {
  if (thenId) {
    const first = __show(jobId);
    await __show(thenId);
    await first;
  } else {
    await __show(jobId);
  }
  const [sheet, mold] = image ? count() : [0, 0];
  const marks = arcs;
  document.getElementById("showmold").checked = false;
  __draw();
  const [, hidden] = image ? count() : [0, 0];
  const detail = els.detail.innerHTML.replace(/<[^>]+>/g, " ").replace(/\s+/g, " ");
  console.log(JSON.stringify({ sheet_px: sheet, mold_px: mold, marks, mold_px_hidden: hidden, detail }));
})().catch((e) => { console.error("FAIL", e); process.exit(1); });
