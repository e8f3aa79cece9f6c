// Loads `drow view`'s page in a real browser (headless Chromium, Debian's package, driven by
// Puppeteer), waits until it has drawn scans with detections, and writes a screenshot. Prints
// one JSON line: what the page says it saw (window.drowView) and the console errors.
//
//   node screenshot.mjs PAGE_URL OUT.png [CHROMIUM]
import puppeteer from "puppeteer-core";

const [url, out, executable = process.env.CHROMIUM || "/usr/bin/chromium"] = process.argv.slice(2);
if (!url || !out) {
  console.error("usage: node screenshot.mjs PAGE_URL OUT.png [CHROMIUM]");
  process.exit(2);
}

const browser = await puppeteer.launch({
  executablePath: executable,
  headless: true,
  // Root in a container has no user namespace for the sandbox; the page is our own.
  args: ["--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage"],
});
const errors = [];
try {
  const page = await browser.newPage();
  page.on("pageerror", (e) => errors.push(String(e.message)));
  page.on("console", (m) => { if (m.type() === "error") errors.push(m.text()); });
  await page.setViewport({ width: 960, height: 640 });
  await page.goto(url, { waitUntil: "load", timeout: 20000 });
  // A few scans drawn, and some detection and track frames among them.
  await page.waitForFunction(
    () => window.drowView && window.drowView.scans >= 5 && window.drowView.detectionFrames >= 2 && window.drowView.trackUpdates >= 2,
    { timeout: 30000, polling: 100 },
  ).catch(() => {});
  await new Promise((r) => setTimeout(r, 300)); // the next animation frame draws the latest scan
  const seen = await page.evaluate(() => {
    const s = window.drowView || {};
    return { connected: s.connected, topics: s.topics, scans: s.scans, detectionFrames: s.detectionFrames, trackUpdates: s.trackUpdates, points: s.points, title: document.title };
  });
  await page.screenshot({ path: out });
  process.stdout.write(JSON.stringify({ seen, errors }) + "\n");
} finally {
  await browser.close();
}
