// Open a page in headless Debian chromium (playwright-core drives it; it downloads no browser) and save
// a screenshot after a real wait: the Rerun web viewer is wasm + WebGL2 on SwiftShader, which virtual
// time (`chromium --screenshot`) does not wait for. CommonJS, so NODE_PATH finds playwright-core.
// usage: node web_viewer_shot.cjs URL OUT_PREFIX TOTAL_S STEP_S  -> OUT_PREFIX-<seconds>.png every STEP_S
const { chromium } = require("playwright-core");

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
    page.on("pageerror", (err) => console.error(`pageerror: ${err.message}`));
    await page.goto(url, { waitUntil: "load", timeout: 60000 });
    for (let t = Number(stepS); t <= Number(totalS); t += Number(stepS)) {
      await page.waitForTimeout(1000 * Number(stepS));
      try {  // a busy machine can stall one frame capture: skip that shot, keep the others
        await page.screenshot({ path: `${out}-${String(t).padStart(3, "0")}.png`, timeout: 90000 });
      } catch (err) {
        console.error(`shot at ${t} s: ${err.message.split("\n")[0]}`);
      }
    }
  } finally {
    await browser.close();
  }
})().catch((err) => { console.error(err); process.exit(1); });
