// Drives the system chromium (puppeteer-core) to the host page and screenshots each named tab of
// the layout: node shot.js URL WAIT_MS OUT.png[=TAB TITLE] ...  (the first without a tab title is
// the layout as opened). Prints the page's errors so a failed render says why.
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
  await page.goto(url, {waitUntil: "load", timeout: 120000});
  await sleep(Number(waitMs));
  for (const spec of shots) {
    const [out, tab] = spec.split("=");
    if (tab) {
      const tabEl = await page.$(`[data-testid="toolbar-tab"][title="${tab}"]`);
      if (!tabEl) { throw new Error("no tab titled " + tab); }
      await tabEl.click();
      await sleep(Math.max(3000, Number(waitMs) / 4));
    }
    await page.screenshot({path: out});
    console.log("wrote " + out);
  }
  await browser.close();
})().catch((e) => { console.error(e); process.exit(1); });
