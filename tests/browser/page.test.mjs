// The preview page in headless Chromium (Debian's /usr/bin/chromium driven by playwright-core).
//
//   node tests/browser/page.test.mjs BASE_URL SCREENSHOT_DIR [CAPTURE_DIR]
//
// CAPTURE_DIR holds a sonar capture (manifest.json, frame_*.png), as `avrecon synth sonar`
// writes it; without it the capture of the service's first sonar example is downloaded. The
// service must run workers: jobs are uploaded through the form and must finish on their own.
// With AVRECON_TEST_TOKENS=ALICE_SECRET,BOB_SECRET the service is expected to have auth on with
// those two tokens, and the auth run is done instead (`authMain`).
// SCREENSHOT_DIR's PNG files are deleted first. Prints one line per check; exits non-zero on the
// first failure.

import fs from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import { chromium } from 'playwright-core';

const [base, shots = 'tests/output/browser', captureArg] = process.argv.slice(2);
if (!base) {
  console.error('usage: node page.test.mjs BASE_URL SCREENSHOT_DIR [CAPTURE_DIR]');
  process.exit(2);
}
const origin = new URL(base).origin;
fs.mkdirSync(shots, { recursive: true });
// Start from no screenshots: one left by an earlier run must not stand for this run's.
for (const f of fs.readdirSync(shots)) if (f.endsWith('.png')) fs.rmSync(path.join(shots, f));
const executablePath = process.env.AVRECON_CHROMIUM || '/usr/bin/chromium';
const TIMEOUT = 60_000;
const BACKGROUND = [0x1b, 0x20, 0x27]; // the viewer's clear colour (viewer.js)
const TOKENS = process.env.AVRECON_TEST_TOKENS ? process.env.AVRECON_TEST_TOKENS.split(',') : null;

function check(ok, what, detail = '') {
  if (!ok) throw new Error(`FAILED: ${what}${detail ? `: ${detail}` : ''}`);
  console.log(`ok - ${what}${detail ? ` (${detail})` : ''}`);
}

/** Whether `fn(arg)` becomes true in the page within TIMEOUT: false, not a throw, when it never
 * does, so that the check that follows fails with its own name. */
async function eventually(page, fn, arg = null) {
  try {
    await page.waitForFunction(fn, arg, { timeout: TIMEOUT });
    return true;
  } catch (e) {
    if (e.name === 'TimeoutError') return false;
    throw e;
  }
}

/** A job's status as the service reports it (not as the page shows it). */
async function serviceStatus(page, id, headers = {}) {
  const r = await page.request.get(`${origin}/v1/jobs/${id}`, { headers });
  return r.ok() ? (await r.json()).status : `HTTP ${r.status()}`;
}

async function captureDir() {
  if (captureArg) return captureArg;
  if (TOKENS) throw new Error('the auth run needs CAPTURE_DIR');
  const dir = fs.mkdtempSync(path.join(os.tmpdir(), 'avrecon-capture-'));
  const examples = await (await fetch(`${base}/v1/examples`)).json();
  const sonar = examples.find((e) => e.kind === 'sonar');
  for (const f of sonar.files) {
    fs.writeFileSync(path.join(dir, f.name), Buffer.from(await (await fetch(`${base}${f.href}`)).arrayBuffer()));
  }
  return dir;
}

/** Non-background pixels of the viewer's canvas: total, in the central half, and one of them. */
async function canvasStats(page) {
  return page.evaluate((bg) => {
    const c = document.querySelector('#viewer canvas');
    const t = document.createElement('canvas');
    t.width = c.width;
    t.height = c.height;
    const ctx = t.getContext('2d', { willReadFrequently: true });
    ctx.drawImage(c, 0, 0);
    const d = ctx.getImageData(0, 0, t.width, t.height).data;
    const drawn = (x, y) => {
      const i = 4 * (y * t.width + x);
      return Math.abs(d[i] - bg[0]) + Math.abs(d[i + 1] - bg[1]) + Math.abs(d[i + 2] - bg[2]) > 40;
    };
    let total = 0; let centre = 0; let hash = 0;
    const samples = []; // pixels in the middle of a drawn patch (not on an antialiased edge)
    for (let y = 0; y < t.height; y++) {
      for (let x = 0; x < t.width; x++) {
        if (!drawn(x, y)) continue;
        total++;
        hash = (hash * 31 + x * 7 + y * 13 + d[4 * (y * t.width + x)]) % 1000000007;
        if (x > t.width / 4 && x < 3 * t.width / 4 && y > t.height / 4 && y < 3 * t.height / 4) centre++;
        if (samples.length < 8 && x > 2 && y > 2 && x < t.width - 2 && y < t.height - 2
          && [-2, 0, 2].every((dx) => [-2, 0, 2].every((dy) => drawn(x + dx, y + dy)))
          && samples.every((s) => Math.hypot(s.px - x, s.py - y) > 12)) {
          samples.push({ px: x, py: y, x: (x + 0.5) * c.clientWidth / t.width, y: (y + 0.5) * c.clientHeight / t.height });
        }
      }
    }
    return { total, centre, hash, samples: samples.map(({ x, y }) => ({ x, y })), pixels: t.width * t.height };
  }, BACKGROUND);
}

async function setToggle(page, prefix, on) {
  const box = page.locator(`#toggle-${prefix}`);
  if (await box.isDisabled()) return false;
  if ((await box.isChecked()) !== on) await box.click();
  return true;
}

async function waitForJob(page, id, status = 'succeeded') {
  const row = page.locator(`#jobs li[data-id="${id}"]`);
  await row.waitFor({ timeout: TIMEOUT });
  await page.waitForFunction(([jid, st]) => {
    const li = document.querySelector(`#jobs li[data-id="${jid}"]`);
    return li && ['succeeded', 'failed', 'cancelled'].includes(li.dataset.status) && (li.dataset.status !== st || li.querySelector('progress').value === 1);
  }, [id, status], { timeout: TIMEOUT });
  return row;
}

async function modelShown(page, what) {
  await page.locator('#viewer[data-loaded="true"]').waitFor({ timeout: TIMEOUT });
  await page.waitForTimeout(200); // one frame for the resize observer
  const stats = await canvasStats(page);
  check(stats.total > 200 && stats.centre > 50, `${what}: the canvas shows the model`,
    `${stats.total} of ${stats.pixels} pixels drawn, ${stats.centre} in the centre`);
  return stats;
}

async function launch() {
  // A fresh profile each run (playwright passes it as --user-data-dir).
  const profile = fs.mkdtempSync(path.join(os.tmpdir(), 'avrecon-chromium-'));
  const context = await chromium.launchPersistentContext(profile, {
    executablePath,
    headless: true,
    viewport: { width: 1280, height: 800 },
    args: ['--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
      '--disable-background-networking', '--disable-component-update', '--disable-sync',
      '--enable-unsafe-swiftshader'],
  });
  return { profile, context };
}

async function main() {
  if (TOKENS) return authMain();
  const capture = await captureDir();
  const frames = fs.readdirSync(capture).filter((f) => /^frame_\d+\./.test(f))
    .sort((a, b) => a.localeCompare(b, undefined, { numeric: true })).map((f) => path.join(capture, f));
  const manifestPath = path.join(capture, 'manifest.json');
  const manifest = JSON.parse(fs.readFileSync(manifestPath, 'utf8'));
  check(frames.length >= 2, 'the capture has frames', `${frames.length} frames in ${capture}`);

  const { profile, context } = await launch();
  const problems = [];
  const foreign = [];
  const streams = [];
  try {
    const page = context.pages()[0] ?? await context.newPage();
    // Chromium logs every 4xx as a console error; those of the deliberately bad uploads are expected.
    let rejecting = false;
    page.on('console', (m) => {
      if (m.type() !== 'error') return;
      if (rejecting && /Failed to load resource: the server responded with a status of 4\d\d/.test(m.text())) return;
      problems.push(`console: ${m.text()}`);
    });
    page.on('pageerror', (e) => problems.push(`page error: ${e.message}`));
    page.on('requestfailed', (r) => {
      // The page closes a job's event stream once it has the final state (and a reload closes
      // all of them): those are aborted by the page itself, not failures.
      if (r.url().endsWith('/events') && r.failure()?.errorText === 'net::ERR_ABORTED') return;
      problems.push(`request failed: ${r.url()} ${r.failure()?.errorText}`);
    });
    page.on('request', (r) => {
      const url = r.url();
      if (!url.startsWith(origin) && !url.startsWith('data:') && !url.startsWith('blob:')) foreign.push(url);
      if (url.endsWith('/events')) streams.push(url);
    });
    page.on('dialog', (d) => d.accept());

    // 1. The page loads, with its modules and the vendored three.js, and no console errors.
    await page.goto(base, { waitUntil: 'networkidle' });
    await page.locator('#demo-buttons button').first().waitFor({ timeout: TIMEOUT });
    check(problems.length === 0, 'the page loads with no console errors', problems.join('; '));
    check(await page.locator('#token-status.prompt').count() === 0 && await page.locator('#token-status').textContent() === '',
      'auth off: no token is asked for');
    check(await page.locator('#examples a[download]').count() >= 4, 'example captures are offered for download');
    const exampleHref = await page.locator('#examples a[download]').first().getAttribute('href');
    const exampleFile = await page.request.get(`${origin}${exampleHref}`);
    check(exampleFile.ok(), 'an example file downloads', `${exampleHref}: ${exampleFile.status()}`);

    // 2. Bad uploads: the problem shows next to the field at fault.
    rejecting = true;
    await page.fill('#manifest', '{"kind": "sonar", "views": [');
    await page.setInputFiles('#capture-files', frames);
    check(await page.locator('#file-rows li.file-row').count() === frames.length, 'the frames are listed as parts',
      (await page.locator('#file-rows .part-name').evaluateAll((xs) => xs.map((x) => x.value))).join(','));
    await page.click('#submit');
    const manifestError = page.locator('#manifest-errors li');
    await manifestError.first().waitFor({ timeout: TIMEOUT });
    check(/not valid JSON/.test(await manifestError.first().textContent()), 'broken JSON: the error is shown under the manifest',
      await manifestError.first().textContent());
    check(await page.getAttribute('#manifest', 'aria-invalid') === 'true', 'broken JSON: the manifest is marked invalid');
    const area = await page.locator('#manifest').boundingBox();
    const errorBox = await manifestError.first().boundingBox();
    check(errorBox.y > area.y && errorBox.y - (area.y + area.height) < 120, 'broken JSON: the error sits right below the manifest');

    const bad = structuredClone(manifest);
    bad.sensor.range_max_m = bad.sensor.range_min_m / 2;
    await page.fill('#manifest', JSON.stringify(bad, null, 2));
    await page.click('#submit');
    await eventually(page, () => /range_max_m/.test(document.getElementById('manifest-errors').textContent));
    const pointers = await page.locator('#manifest-errors li code').allTextContents();
    check(pointers.includes('/sensor/range_max_m') && await page.getAttribute('#manifest', 'aria-invalid') === 'true',
      'range_max_m < range_min_m: the pointer /sensor/range_max_m is shown under the manifest',
      `${pointers.join(', ')}: ${await manifestError.first().textContent().catch(() => 'no error shown')}`);
    const selected = await page.evaluate(() => {
      const m = document.getElementById('manifest');
      return [m.value.slice(m.selectionStart, m.selectionEnd), m.scrollTop];
    });
    check(selected[0] === '"range_max_m"' && selected[1] > 0, 'the manifest scrolls to and selects the key at fault', `${selected[0]}, scrollTop ${selected[1]}`);
    await page.screenshot({ path: path.join(shots, 'upload-error-1280.png') });

    const notImage = path.join(fs.mkdtempSync(path.join(os.tmpdir(), 'avrecon-bad-')), 'frame_1.png');
    fs.writeFileSync(notImage, 'this is not an image');
    await page.click('#clear');
    await page.setInputFiles('#manifest-file', manifestPath);
    await page.waitForFunction(() => document.getElementById('manifest').value.includes('"kind"'));
    await page.setInputFiles('#capture-files', [frames[0], notImage, ...frames.slice(2)]);
    await page.click('#submit');
    const rowError = page.locator('#part-errors-1 li');
    await rowError.waitFor({ timeout: TIMEOUT });
    check(/frame\[1\]/.test(await rowError.textContent()), 'a bad frame: the error is shown in the row of frame[1]', await rowError.textContent());
    check(await page.locator('#manifest-errors li').count() === 0, 'a bad frame: nothing is blamed on the manifest');

    rejecting = false;

    // 3. A good upload through the form; the list follows it by SSE to done.
    await page.click('#clear');
    await page.setInputFiles('#manifest-file', manifestPath);
    await page.waitForFunction(() => document.getElementById('manifest').value.includes('"kind"'));
    await page.setInputFiles('#capture-files', frames);
    const [created] = await Promise.all([
      page.waitForResponse((r) => r.url().endsWith('/v1/jobs') && r.request().method() === 'POST'),
      page.click('#submit'),
    ]);
    check(created.status() === 202, 'the upload is accepted', String(created.status()));
    const job = await created.json();
    const row = await waitForJob(page, job.id);
    check(await row.getAttribute('data-status') === 'succeeded', 'the uploaded job succeeds', await row.getAttribute('data-status'));
    check(await row.locator('progress').evaluate((p) => p.value) === 1, 'its progress bar reaches done');
    check(streams.some((u) => u.includes(job.id)), 'the list followed the job by its event stream');

    // 3b. Live progress and Cancel, with the test harness's `test` kind (a job that steps
    // slowly, then waits to be cancelled) when the service has it.
    const info = await (await page.request.get(`${origin}/v1/info`)).json();
    if (info.kinds.includes('test')) {
      await page.click('#clear');
      await page.fill('#manifest', JSON.stringify({ kind: 'test', steps: 20, step_ms: 100, wait_for_cancel: true }));
      const [slow] = await Promise.all([
        page.waitForResponse((r) => r.url().endsWith('/v1/jobs') && r.request().method() === 'POST'),
        page.click('#submit'),
      ]);
      const slowJob = await slow.json();
      const slowRow = page.locator(`#jobs li[data-id="${slowJob.id}"]`);
      const seen = new Set();
      for (let i = 0; i < 400 && seen.size < 2; i++) {
        const [st, value] = await slowRow.evaluate((li) => [li.dataset.status, li.querySelector('progress').value]).catch(() => ['', 0]);
        if (st === 'running' && value > 0 && value < 1) seen.add(value);
        await page.waitForTimeout(25);
      }
      check(seen.size >= 2, 'the progress bar moves while the job runs', [...seen].map((v) => v.toFixed(2)).join(' → '));
      await slowRow.locator('button', { hasText: 'Cancel' }).click();
      const shown = await eventually(page, (id) => document.querySelector(`#jobs li[data-id="${id}"]`)?.dataset.status === 'cancelled', slowJob.id);
      const cancelled = await serviceStatus(page, slowJob.id);
      check(shown && cancelled === 'cancelled', 'Cancel stops the running job', `the list shows ${await slowRow.getAttribute('data-status')}, the service says ${cancelled}`);
      await page.locator(`#jobs li[data-id="${job.id}"] .job-select`).click();
    } else {
      console.log('skip - no `test` kind here: live progress and Cancel are not checked');
    }

    // 4. The job view: model, toggles, picking, evaluation, artifacts, result download.
    const all = await modelShown(page, 'uploaded sonar job');
    const types = await page.locator('#toggles input').evaluateAll((xs) => xs.map((x) => [x.dataset.prefix, !x.disabled]));
    for (const p of ['boundary', 'cuboid', 'plane', 'reflector', 'point', 'sensor']) {
      check(types.some(([t]) => t === p), `a toggle for ${p}`);
    }
    const enabled = types.filter(([, on]) => on).map(([t]) => t);
    for (const p of enabled) await setToggle(page, p, false);
    const none = await canvasStats(page);
    check(none.total < all.total / 50, 'all toggles off: the elements are hidden', `${none.total} pixels left of ${all.total}`);
    await setToggle(page, 'point', true);
    const points = await canvasStats(page);
    check(points.total > 20 && points.total < all.total, 'points on: only the points are drawn', `${points.total} pixels`);
    check(points.samples.length > 0, 'a point is drawn to click on');
    for (const position of points.samples) {
      await page.click('#viewer canvas', { position });
      if (await page.locator('#picked h4').count()) break;
    }
    await page.locator('#picked h4').waitFor({ timeout: 5000 });
    const pickedName = await page.locator('#picked h4').textContent();
    check(/^point:\d+$/.test(pickedName), 'clicking a point shows its extras', `${pickedName}: ${(await page.locator('#picked dl').textContent()).slice(0, 80)}`);
    check(await page.locator('#picked dt', { hasText: 'position_m' }).count() === 1, 'the extras list position_m');
    await page.focus('#viewer canvas');
    await page.keyboard.press('-');
    const zoomed = await canvasStats(page);
    check(zoomed.hash !== points.hash, 'the − key zooms the model out', `${zoomed.total} vs ${points.total} pixels`);
    await page.keyboard.press('Escape');
    check(await page.locator('#picked h4').count() === 0, 'Escape clears the selection');
    for (const p of enabled) await setToggle(page, p, true);
    await page.click('#fit');
    const again = await canvasStats(page);
    check(Math.abs(again.total - all.total) <= all.total * 0.02, 'all toggles back on: the model is as before', `${again.total} vs ${all.total}`);
    await setToggle(page, 'sensor', false);
    const noSensors = await canvasStats(page);
    check(noSensors.hash !== all.hash, 'sensors off changes the picture', `${noSensors.total} vs ${all.total} pixels`);
    await setToggle(page, 'sensor', true);
    check(await page.locator('#evaluation table').count() >= 1, 'the evaluation table is shown',
      (await page.locator('#evaluation dl').textContent()).slice(0, 80));
    const thumbs = page.locator('#artifacts .gallery img');
    check(await thumbs.count() >= frames.length, 'the feature overlays are in the gallery', `${await thumbs.count()} images`);
    await eventually(page, () => [...document.querySelectorAll('#artifacts img')].every((i) => i.complete && i.naturalWidth > 0));
    const sizes = await page.locator('#artifacts img').evaluateAll((xs) => xs.map((x) => (x.complete ? x.naturalWidth : 0)));
    check(sizes.length >= frames.length && sizes.every((w) => w > 0), 'every thumbnail loaded', `widths ${sizes.join(', ')}`);
    const resultHref = await page.locator('a', { hasText: 'Download result JSON' }).getAttribute('href');
    const result = await page.request.get(`${origin}${resultHref}`);
    check(result.ok() && 'points' in (await result.json()), 'the result JSON downloads');
    await page.screenshot({ path: path.join(shots, 'sonar-1280.png'), fullPage: true });

    // 5. Try a demo: one click, the service synthesises the capture, a model appears.
    for (const example of await page.locator('#demo-buttons button').evaluateAll((bs) => bs.map((b) => b.dataset.example))) {
      const [demo] = await Promise.all([
        page.waitForResponse((r) => r.url().includes(`/v1/examples/${example}/jobs`)),
        page.click(`#demo-buttons button[data-example="${example}"]`),
      ]);
      check(demo.status() === 202, `demo ${example} starts a job`);
      const demoJob = await demo.json();
      await waitForJob(page, demoJob.id);
      await page.waitForFunction((id) => location.hash === `#job=${id}`, demoJob.id);
      await modelShown(page, `demo ${example}`);
      await page.screenshot({ path: path.join(shots, `demo-${example}-1280.png`) });
    }
    const roomTypes = await page.locator('#toggles input:not([disabled])').evaluateAll((xs) => xs.map((x) => x.dataset.prefix));
    check(roomTypes.includes('boundary') && roomTypes.includes('reflector'), 'the room model has boundaries and reflectors', roomTypes.join(','));
    // The room job's floor plan is shown in the job view, decoded.
    await page.waitForFunction(() => { const i = document.querySelector('#floor-plan img'); return i && i.complete && i.naturalWidth > 0; }, null, { timeout: TIMEOUT });
    const planWidth = await page.locator('#floor-plan img').evaluate((i) => i.naturalWidth);
    check(planWidth >= 200, 'the room job shows its floor plan', `${planWidth} px wide`);

    // 6. Keyboard: the controls are reachable with Tab and show a focus ring.
    await page.locator('body').focus();
    let reached = false;
    for (let i = 0; i < 60 && !reached; i++) {
      await page.keyboard.press('Tab');
      reached = await page.evaluate(() => document.activeElement?.id === 'submit');
    }
    const ring = await page.evaluate(() => getComputedStyle(document.activeElement).outlineStyle);
    check(reached && ring !== 'none', 'Tab reaches the submit button, with a visible focus ring', ring);

    // 7. Narrow screen: no sideways scrolling, the model still shows.
    await page.setViewportSize({ width: 390, height: 844 });
    await page.reload({ waitUntil: 'networkidle' });
    await modelShown(page, 'narrow screen');
    const overflow = await page.evaluate(() => document.documentElement.scrollWidth - window.innerWidth);
    check(overflow <= 1, 'narrow screen: nothing sticks out sideways', `${overflow}px`);
    await page.screenshot({ path: path.join(shots, 'narrow-390.png'), fullPage: true });
    await page.evaluate(() => document.getElementById('job-view').scrollIntoView());
    await page.screenshot({ path: path.join(shots, 'narrow-390-job.png') });
    await page.setViewportSize({ width: 1280, height: 800 });

    // 8. Delete from the list.
    const demoRow = page.locator('#jobs li').first();
    const demoId = await demoRow.getAttribute('data-id');
    await demoRow.locator('button', { hasText: 'Delete' }).click();
    await page.locator(`#jobs li[data-id="${demoId}"]`).waitFor({ state: 'detached', timeout: TIMEOUT });
    check((await page.request.get(`${origin}/v1/jobs/${demoId}`)).status() === 404, 'Delete removes the job');

    check(foreign.length === 0, 'nothing was fetched from outside the service', foreign.join(' '));
    check(problems.length === 0, 'no console errors in the whole run', problems.join('; '));
  } finally {
    await context.close();
    fs.rmSync(profile, { recursive: true, force: true });
  }
}

/** The page with auth on: the token prompt, alice's upload to a drawn model, bob's empty list. */
async function authMain() {
  const [alice, bob] = TOKENS;
  const frames = fs.readdirSync(captureArg).filter((f) => /^frame_\d+\./.test(f))
    .sort((a, b) => a.localeCompare(b, undefined, { numeric: true })).map((f) => path.join(captureArg, f));
  const manifestPath = path.join(captureArg, 'manifest.json');
  const direct = await fetch(`${base}/v1/jobs`);
  check(direct.status === 401 && /^Bearer/.test(direct.headers.get('www-authenticate') ?? ''),
    'the service has auth on', `${direct.status} ${direct.headers.get('www-authenticate')}`);

  const { profile, context } = await launch();
  const problems = [];
  const foreign = [];
  const unauthorized = []; // the expected 401s: console lines for /v1 answers of 401
  const sent = []; // [url, Authorization header] of every /v1 request
  try {
    const page = context.pages()[0] ?? await context.newPage();
    page.on('console', (m) => {
      if (m.type() !== 'error') return;
      const at = m.location()?.url ?? '';
      if (m.text() === 'Failed to load resource: the server responded with a status of 401 (Unauthorized)'
        && new URL(at, origin).origin === origin && new URL(at, origin).pathname.startsWith('/v1/')) {
        unauthorized.push(at);
        return;
      }
      problems.push(`console: ${m.text()} (${at})`);
    });
    page.on('pageerror', (e) => problems.push(`page error: ${e.message}`));
    page.on('requestfailed', (r) => {
      if (r.url().endsWith('/events') && r.failure()?.errorText === 'net::ERR_ABORTED') return;
      problems.push(`request failed: ${r.url()} ${r.failure()?.errorText}`);
    });
    page.on('request', (r) => {
      const url = r.url();
      if (!url.startsWith(origin) && !url.startsWith('data:') && !url.startsWith('blob:')) foreign.push(url);
      if (url.startsWith(`${origin}/v1/`)) sent.push([url, r.headers().authorization ?? '']);
    });
    page.on('dialog', (d) => d.accept());
    const status = page.locator('#token-status');
    // Whether the prompt comes up saying `pattern`, and what it says.
    const promptShown = async (pattern) => {
      const ok = await eventually(page, (src) => {
        const s = document.getElementById('token-status');
        return s.classList.contains('prompt') && new RegExp(src).test(s.textContent);
      }, pattern.source);
      return [ok, await status.textContent()];
    };
    const useToken = async (secret) => {
      await page.fill('#token', secret);
      await page.press('#token', 'Enter');
    };
    const accepted = () => eventually(page, () => document.getElementById('token-status').classList.contains('ok'));

    // 1. No token: the page loads, every /v1 call is refused, and the prompt says why.
    await page.goto(base, { waitUntil: 'networkidle' });
    const [prompted, prompt] = await promptShown(/needs a token/);
    check(prompted, 'with no token the page prompts for one', prompt);
    check(unauthorized.length > 0 && problems.length === 0, 'the page loads with no console errors but the expected 401s',
      `${unauthorized.length} × 401; ${problems.join('; ')}`);
    check(/Enter a token/.test(await page.locator('#jobs').textContent()), 'the jobs list asks for a token, not an error',
      await page.locator('#jobs').textContent());
    check(await page.locator('#jobs .error, #demo-buttons .error').count() === 0, 'no generic error is shown');
    await page.screenshot({ path: path.join(shots, 'token-prompt-1280.png') });
    await page.screenshot({ path: path.join(shots, 'token-prompt-header.png'), clip: { x: 0, y: 0, width: 1280, height: 160 } });
    const box = await page.locator('#token').boundingBox();
    const promptBox = await status.boundingBox();
    check(Math.abs(promptBox.x - box.x) < 200 && promptBox.y - (box.y + box.height) < 40, 'the prompt sits next to the token field',
      `field at ${Math.round(box.x)},${Math.round(box.y)}, prompt at ${Math.round(promptBox.x)},${Math.round(promptBox.y)}`);
    check(await page.getAttribute('#token', 'type') === 'password', 'the token field is a password field');
    check(await page.locator('label[for="token"]').count() === 1, 'the token field has a label');

    // Keyboard: Tab reaches the token field with a focus ring.
    await page.locator('body').focus();
    let reached = false;
    for (let i = 0; i < 20 && !reached; i++) {
      await page.keyboard.press('Tab');
      reached = await page.evaluate(() => document.activeElement?.id === 'token');
    }
    const ring = await page.evaluate(() => getComputedStyle(document.activeElement).outlineStyle);
    check(reached && ring !== 'none', 'Tab reaches the token field, with a visible focus ring', ring);

    // 2. Alice's token: kept in sessionStorage only, never in the URL; the service accepts it.
    await page.keyboard.type(alice);
    await page.keyboard.press('Enter');
    const aliceIn = await accepted();
    const asAlice = await serviceStatus(page, 'no-such-job', { Authorization: `Bearer ${alice}` });
    check(aliceIn && asAlice !== 'HTTP 401', "alice's token is accepted", `${await status.textContent()}; the service answers her ${asAlice}`);
    const stored = await page.evaluate(() => [sessionStorage.getItem('avrecon.token'), JSON.stringify(localStorage)]);
    check(stored[0] === alice && !stored[1].includes(alice), 'the token is in sessionStorage, not localStorage');
    check(await page.inputValue('#token') === '', 'the field is emptied once the token is set');
    await page.locator('#demo-buttons button').first().waitFor({ timeout: TIMEOUT });
    check(await page.locator('#examples a[download]').count() >= 4, 'the examples are listed with the token');
    check(/No jobs yet/.test(await page.locator('#jobs').textContent()), 'alice starts with no jobs');
    await page.locator('#examples button', { hasText: 'Load into the form' }).first().click();
    await eventually(page, () => document.querySelectorAll('#file-rows li.file-row').length > 0
      && document.getElementById('manifest').value.includes('"kind"'));
    const loadedRows = await page.locator('#file-rows li.file-row').count();
    let loadedKind = null;
    try { loadedKind = JSON.parse(await page.inputValue('#manifest')).kind; } catch { /* not JSON: fails below */ }
    check(loadedRows > 0 && ['sonar', 'room'].includes(loadedKind), 'with the token, an example loads into the form',
      `${loadedRows} parts, kind ${loadedKind}`);
    const exampleLink = page.locator('#examples a[download]').first();
    const [exampleSaved] = await Promise.all([page.waitForEvent('download', { timeout: TIMEOUT }), exampleLink.click()]);
    check(exampleSaved.suggestedFilename() === await exampleLink.getAttribute('download')
      && fs.statSync(await exampleSaved.path()).size > 0, 'with the token, an example file downloads', exampleSaved.suggestedFilename());
    await page.click('#clear');

    // 3. An upload through the form, followed live to done; the model is drawn, thumbnails load.
    await page.setInputFiles('#manifest-file', manifestPath);
    await page.waitForFunction(() => document.getElementById('manifest').value.includes('"kind"'));
    await page.setInputFiles('#capture-files', frames);
    const [created] = await Promise.all([
      page.waitForResponse((r) => r.url().endsWith('/v1/jobs') && r.request().method() === 'POST'),
      page.click('#submit'),
    ]);
    check(created.status() === 202, "alice's upload is accepted", String(created.status()));
    const job = await created.json();
    const row = await waitForJob(page, job.id);
    check(await row.getAttribute('data-status') === 'succeeded', "alice's job succeeds");
    check(await row.locator('progress').evaluate((p) => p.value) === 1, 'its progress bar reaches done');
    const events = sent.filter(([u]) => u.endsWith(`/v1/jobs/${job.id}/events`));
    check(events.length > 0 && events.every(([, a]) => a === `Bearer ${alice}`), 'the event stream is read with the token',
      `${events.length} stream(s)`);

    // Live progress by the fetch-read event stream, with the harness's slow `test` kind.
    const info = await (await page.request.get(`${origin}/v1/info`, { headers: { Authorization: `Bearer ${alice}` } })).json();
    if (info.kinds.includes('test')) {
      await page.click('#clear');
      await page.fill('#manifest', JSON.stringify({ kind: 'test', steps: 20, step_ms: 100, wait_for_cancel: true }));
      const [slow] = await Promise.all([
        page.waitForResponse((r) => r.url().endsWith('/v1/jobs') && r.request().method() === 'POST'),
        page.click('#submit'),
      ]);
      const slowJob = await slow.json();
      const slowRow = page.locator(`#jobs li[data-id="${slowJob.id}"]`);
      const seen = new Set();
      for (let i = 0; i < 400 && seen.size < 2; i++) {
        const [st, value] = await slowRow.evaluate((li) => [li.dataset.status, li.querySelector('progress').value]).catch(() => ['', 0]);
        if (st === 'running' && value > 0 && value < 1) seen.add(value);
        await page.waitForTimeout(25);
      }
      check(seen.size >= 2, 'with the token the progress bar moves while the job runs', [...seen].map((v) => v.toFixed(2)).join(' → '));
      await slowRow.locator('button', { hasText: 'Cancel' }).click();
      const shown = await eventually(page, (id) => document.querySelector(`#jobs li[data-id="${id}"]`)?.dataset.status === 'cancelled', slowJob.id);
      const cancelled = await serviceStatus(page, slowJob.id, { Authorization: `Bearer ${alice}` });
      check(shown && cancelled === 'cancelled', 'Cancel works with the token', `the list shows ${await slowRow.getAttribute('data-status')}, the service says ${cancelled}`);
    } else {
      console.log('skip - no `test` kind here: live progress is not checked');
    }

    await page.locator(`#jobs li[data-id="${job.id}"] .job-select`).click();
    await modelShown(page, "alice's sonar job");
    const thumbs = page.locator('#artifacts .gallery img');
    check(await thumbs.count() >= frames.length, 'the artifacts are in the gallery', `${await thumbs.count()} images`);
    await page.waitForFunction(() => [...document.querySelectorAll('#artifacts img')].every((i) => i.complete && i.naturalWidth > 0), null, { timeout: TIMEOUT });
    const srcs = await thumbs.evaluateAll((xs) => xs.map((x) => x.src));
    check(srcs.every((s) => s.startsWith('blob:')), 'every thumbnail loaded, fetched with the token', srcs[0]);
    const model = sent.filter(([u]) => u.endsWith(`/v1/jobs/${job.id}/model.glb`) || u.includes(`/v1/jobs/${job.id}/model`));
    check(model.length > 0 && model.every(([, a]) => a === `Bearer ${alice}`), 'the model is fetched with the token');
    const [saved] = await Promise.all([
      page.waitForEvent('download', { timeout: TIMEOUT }),
      page.click('a:has-text("Download result JSON")'),
    ]);
    const savedPath = await saved.path();
    const savedJson = JSON.parse(fs.readFileSync(savedPath, 'utf8'));
    check(saved.suggestedFilename() === `result-${job.id}.json` && 'points' in savedJson, 'the result JSON downloads with the token',
      saved.suggestedFilename());
    await page.screenshot({ path: path.join(shots, 'auth-sonar-1280.png'), fullPage: true });

    // A demo: the examples routes are under /v1 too.
    const example = await page.locator('#demo-buttons button').first().getAttribute('data-example');
    const [demo] = await Promise.all([
      page.waitForResponse((r) => r.url().includes(`/v1/examples/${example}/jobs`)),
      page.click(`#demo-buttons button[data-example="${example}"]`),
    ]);
    check(demo.status() === 202, `with the token, demo ${example} starts a job`);
    const demoJob = await demo.json();
    await waitForJob(page, demoJob.id);
    await page.waitForFunction((id) => location.hash === `#job=${id}`, demoJob.id);
    await modelShown(page, `demo ${example} with the token`);
    check(!page.url().includes(alice), 'the token is never in the URL', page.url());

    // 4. Bob's token: alice's jobs are not his, the list is empty and her job view is gone.
    await useToken(bob);
    check(await accepted(), "bob's token is accepted", await status.textContent());
    await page.waitForFunction(() => /No jobs yet/.test(document.getElementById('jobs').textContent), null, { timeout: TIMEOUT });
    check(await page.locator('#jobs li[data-id]').count() === 0, 'bob sees no jobs: the isolation shows in the list');
    check(await page.locator('#viewer').count() === 0 && !page.url().includes('#job='), "alice's job view is closed for bob");

    // 5. A wrong token: the 401 prompt, the list asks for a token, the focus is back in the field.
    const before401 = unauthorized.length;
    await useToken('not-a-known-token-0000000');
    const [refused, wrong] = await promptShown(/not accepted/);
    check(refused, 'a wrong token brings up the 401 prompt', wrong);
    check(unauthorized.length > before401, 'the wrong token was refused with 401', `${unauthorized.length - before401} × 401`);
    await eventually(page, () => /Enter a token/.test(document.getElementById('jobs').textContent));
    const wrongList = await page.locator('#jobs').textContent();
    check(/Enter a token/.test(wrongList) && await page.locator('#jobs li[data-id]').count() === 0,
      'with the wrong token the jobs list asks for a token', wrongList.slice(0, 80));
    check(await page.evaluate(() => document.activeElement?.id) === 'token', 'the focus is back in the token field');
    await page.evaluate(() => window.scrollTo(0, 0));
    await page.screenshot({ path: path.join(shots, 'token-wrong-1280.png'), clip: { x: 0, y: 0, width: 1280, height: 160 } });

    // 6. Back to alice: her jobs are there again; Forget drops the token.
    await useToken(alice);
    const back = await accepted();
    await eventually(page, (id) => document.querySelector(`#jobs li[data-id="${id}"]`) !== null, job.id);
    check(back && await page.locator(`#jobs li[data-id="${job.id}"]`).count() === 1, "alice's token again: her jobs are back",
      `${await page.locator('#jobs li[data-id]').count()} jobs listed`);
    await page.click('#token-forget');
    const [forgotten, forgetText] = await promptShown(/needs a token/);
    check(forgotten, 'Forget brings the token prompt back', forgetText);
    check(await page.evaluate(() => sessionStorage.getItem('avrecon.token')) === null, 'Forget removes the token from sessionStorage');
    check(sent.every(([u]) => !u.includes(alice) && !u.includes(bob)), 'no request URL carries a token');
    check(foreign.length === 0, 'nothing was fetched from outside the service', foreign.join(' '));
    check(problems.length === 0, 'no console errors in the whole run but the expected 401s', problems.join('; '));
  } finally {
    await context.close();
    fs.rmSync(profile, { recursive: true, force: true });
  }
}

main().then(() => console.log('all browser checks passed'), (e) => {
  console.error(e.stack || String(e));
  process.exit(1);
});
