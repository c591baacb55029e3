// Open the Rerun web viewer in headless Debian chromium (playwright-core drives it; it downloads no
// browser) and watch it: every 250 ms what the viewer holds (its Viewer Control state: the newest
// time of the `time` timeline), and a screenshot STEP_S after the previous one. Real waits: the viewer
// is wasm + WebGL2 on SwiftShader, which virtual time (`chromium --screenshot`) does not wait for.
// CommonJS, so NODE_PATH finds playwright-core.
// usage: node web_probe.cjs URL OUT_PREFIX TOTAL_S STEP_S
// stdout: JSON lines {event: "open", wall_ms} | {event: "state", t_ms, app, end_s, long_ms} |
// {event: "shot", t_ms, path}; long_ms: the page's main-thread tasks over 50 ms since the previous
// look (PerformanceObserver "longtask"), the viewer's frames and its shader builds among them.
const { chromium } = require("playwright-core");

// The state is an encoded rerun.viewer_control GetStateResponse: read with a schema-less protobuf
// walk (field 3: recordings; in one, field 2: timelines {1: {1: name}, 3: {2: end}}; ns for duration).
function varint(b, i) {
  let r = 0n, s = 0n;
  for (;;) { const c = b[i++]; r |= BigInt(c & 0x7f) << s; s += 7n; if (c < 0x80) return [r, i]; }
}
function fields(b) {
  const out = {}; let i = 0;
  while (i < b.length) {
    let key; [key, i] = varint(b, i);
    const f = Number(key >> 3n), wire = Number(key & 7n); let v;
    if (wire === 0) { [v, i] = varint(b, i); v = Number(v); }
    else if (wire === 2) { let n; [n, i] = varint(b, i); v = b.subarray(i, i + Number(n)); i += Number(n); }
    else if (wire === 1) { i += 8; continue; } else if (wire === 5) { i += 4; continue; }
    else throw new Error(`wire type ${wire}`);
    if (i > b.length) throw new Error("truncated");
    (out[f] = out[f] || []).push(v);
  }
  return out;
}
const text = (b) => Buffer.from(b).toString("utf8");
function timelineEndS(state, name) {
  for (const rec of fields(state)[3] || []) {
    for (const tl of fields(rec)[2] || []) {
      const t = fields(tl);
      if (!t[1] || text(fields(t[1][0])[1][0]) !== name || !t[3]) continue;
      const end = fields(t[3][0])[2];
      if (end) return end[0] / 1e9;
    }
  }
  return null;
}

(async () => {
  const [url, out, totalS, stepS] = process.argv.slice(2);
  const browser = await chromium.launch({
    executablePath: process.env.CHROMIUM || "/usr/bin/chromium",
    args: ["--no-sandbox", "--use-gl=angle", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
      "--ignore-gpu-blocklist", "--disable-background-networking", "--disable-component-update",
      "--disable-sync", "--no-first-run", "--disable-quic",
      // nothing leaves the machine (the welcome page would fetch an examples manifest)
      "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1"],
  });
  try {
    const page = await browser.newPage({ viewport: { width: 1600, height: 900 } });
    await page.addInitScript(() => {
      window.__longTasks = [];
      new PerformanceObserver((list) => {
        for (const e of list.getEntries()) window.__longTasks.push(Math.round(e.duration));
      }).observe({ entryTypes: ["longtask"] });
    });
    page.on("pageerror", (err) => console.error(`pageerror: ${err.message}`));
    const t0 = Date.now();
    console.log(JSON.stringify({ event: "open", wall_ms: t0 }));
    await page.goto(url, { waitUntil: "load", timeout: 60000 });
    const until = t0 + 1000 * Number(totalS);
    // two loops at once, so a slow screenshot (seconds on a busy machine) leaves the looks dense
    const looks = (async () => {
      while (Date.now() < until) {
        const [now, state, long] = await page.evaluate(
          () => [Date.now(), window._handle ? Array.from(window._handle.viewer_state()) : null,
            window.__longTasks.splice(0)]);
        const end = state ? timelineEndS(Uint8Array.from(state), "time") : null;
        console.log(JSON.stringify({ event: "state", t_ms: now - t0, app: state !== null, end_s: end,
          long_ms: long }));
        await page.waitForTimeout(250);
      }
    })();
    const shots = (async () => {
      while (Date.now() + 1000 * Number(stepS) < until) {
        await page.waitForTimeout(1000 * Number(stepS));
        const path = `${out}-${String(Date.now() - t0).padStart(6, "0")}.png`;
        try {  // a busy machine can stall one frame capture: skip that shot, keep the others
          await page.screenshot({ path, timeout: 90000 });
          console.log(JSON.stringify({ event: "shot", t_ms: Date.now() - t0, path }));
        } catch (err) {
          console.error(`shot: ${err.message.split("\n")[0]}`);
        }
      }
    })();
    await Promise.all([looks, shots]);
  } finally {
    await browser.close();
  }
})().catch((err) => { console.error(err); process.exit(1); });
