// Drives the system chromium (puppeteer-core) to the host page and screenshots tabs of the layout:
// node shot.js URL WAIT_MS OUT.png[=TAB TITLE] ...  (OUT.png without a title: the tab as opened).
// Prints the page's errors so a failed render says why. With SHOT_TRIGGER=1 (a live run) it opens
// the first shot's tab at once (a hidden tab's panels do not subscribe), prints "ready" after the
// wait and shoots when a line arrives on stdin.
const puppeteer = require(process.env.PUPPETEER_CORE);
const sleep = (ms) => new Promise((r) => setTimeout(r, ms));
(async () => {
  const [url, waitMs, ...shots] = process.argv.slice(2);
  const browser = await puppeteer.launch({executablePath: process.env.CHROMIUM, headless: true,
    args: ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--window-size=1600,1000"]});
  const page = await browser.newPage();
  await page.setViewport({width: 1600, height: 1000});
  page.on("console", (m) => { if (m.type() === "error" || m.text().startsWith("host:")) console.log("page: " + m.text().slice(0, 400)); });
  page.on("pageerror", (e) => console.log("page error: " + e.message.slice(0, 400)));
  const openTab = async (tab) => {
    const el = await page.waitForSelector(`[data-testid="toolbar-tab"][title="${tab}"]`, {timeout: 60000});
    await el.click();
  };
  await page.goto(url, {waitUntil: "load", timeout: 120000});
  const trigger = process.env.SHOT_TRIGGER === "1";
  const first = shots[0].split("=")[1];
  if (trigger && first) { await openTab(first); }
  await sleep(Number(waitMs));
  if (trigger) {
    console.log("ready");
    await new Promise((resolve) => process.stdin.once("data", resolve));
  }
  for (const [i, spec] of shots.entries()) {
    const [out, tab] = spec.split("=");
    if (tab && !(trigger && i === 0)) {
      await openTab(tab);
      await sleep(Math.max(3000, Number(waitMs) / 4));
    }
    await page.screenshot({path: out});
    console.log("wrote " + out);
  }
  await browser.close();
})().catch((e) => { console.error(e); process.exit(1); });
