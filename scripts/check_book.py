#!/usr/bin/env python3
"""Open every page of the built book in headless Chromium and check what a reader gets.

Usage (``make check-book`` runs it on the smoke-size build)::

    .venv/bin/python scripts/check_book.py --html _build/smoke/_build/html --toc book/_toc.yml

The HTML folder is served by ``http.server`` on 127.0.0.1 (a free port, in a thread) and
every ``.html`` page in it (not ``_static``/``_sources``/``_images``/``jupyter_execute``;
``search.html``, ``genindex.html`` and ``py-modindex.html`` are Sphinx's own, not the
book's, and are skipped; a redirect-only page such as ``index.html`` passes when its target
exists) is opened with Playwright in Debian's Chromium (``/usr/bin/chromium``, started by
Playwright with a fresh temporary ``--user-data-dir`` and flags that stop its background
network calls; Playwright's own browser download is never used), each page in a new
browser context, as a first-time reader sees it. A page FAILS when:

1. **error outputs**: it has a notebook error output (myst-nb renders an ``error`` output as
   ``div.cell_output div.output.traceback``), any cell output whose text contains
   ``Traceback (most recent call last)``, or a stderr output (``div.output.stderr``) with a
   line that starts with an exception name (``ValueError: ...``, ``foo.BarError``,
   ``...Exception``). Warnings on stderr (``RuntimeWarning: ...``) are content the chapters
   show on purpose (``stderr_output: show``) and pass. A ``<Figure size WxH with N Axes>``
   text output (a figure that was not rendered as an image) fails too;
2. **console errors**: the page (or a frame in it) logs a ``console.error`` or throws an
   uncaught exception, unless the message matches an ``--allow-console`` pattern (for known
   upstream bugs; the OK line counts them);
3. **math**: the page has math (``.math`` elements, Sphinx's and myst's rendering of
   ``$...$``/``$$...$$``/``{math}``) and MathJax is not loaded from the local server, or
   after ``MathJax.startup.promise`` some ``.math`` element holds no ``mjx-container``, or
   MathJax reports an error (``mjx-merror``);
4. **images**: an ``<img>`` that, once loaded (lazy ones are made eager), has
   ``naturalWidth == 0``;
5. **animations**: every iframe with a meshcat page (``srcdoc`` holding ``MeshCat.Viewer``,
   or inside ``div.i2f-animation``, as :func:`i2f_tutorial.book.embed` writes it) is
   scrolled into view (the iframes load lazily) and must, within the
   timeout, have the viewer (``window.viewer``, a ``<canvas>`` with a WebGL context, at least
   one mesh in the scene) and a loaded, playing animation (``viewer.animator``: actions,
   duration > 0); then its frames must advance: within ``--anim-wait`` s (sampled every
   0.5 s) the animation time changes and the frame the viewer renders
   (``viewer.capture_image()``, the canvas as PNG) differs from the first one;
6. **network**: any request other than to ``http://127.0.0.1:<port>``, ``data:``, ``blob:``
   or ``about:`` (it is aborted, never sent), any WebSocket, any resource element in the DOM
   (``script``/``link``/``img``/``iframe``/``source``/...) pointing elsewhere, any request
   of the local server answered with a status >= 400 (a 404), or a local request that fails.

With ``--toc``, every file of the Jupyter Book table of contents must have its page, or that
page fails as missing. Output: one line per page, ``OK <page> (...)`` or
``FAIL <page>: <reason>; <reason>``, then ``N passed, M failed`` alone on the last line; the
exit status is 1 when a page failed or none was found, 2 on a usage error.
"""
from __future__ import annotations

import argparse
import base64
import contextlib
import functools
import http.server
import re
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

CHROMIUM = "/usr/bin/chromium"
#: Flags for Debian's Chromium on a machine without network: no background calls home,
#: no first-run tasks, no QUIC; WebGL (meshcat) on the CPU via SwiftShader, which newer
#: Chromium only allows for WebGL when asked explicitly.
CHROMIUM_FLAGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--enable-unsafe-swiftshader",
]
#: Sphinx's generated pages (not chapters of the book).
SKIP_PAGES = {"search.html", "genindex.html", "py-modindex.html"}
#: Folders of the build that hold assets, not pages.
SKIP_DIRS = {"_static", "_sources", "_images", "_downloads", "jupyter_execute", ".doctrees"}
LOCAL_SCHEMES = ("data:", "blob:", "about:")
TRACEBACK = "Traceback (most recent call last)"
#: A stderr line that reports an exception: starts with a (dotted) name ending in Error or
#: Exception, followed by ':' or the end of the line. Warnings ("RuntimeWarning:") pass.
EXCEPTION_LINE = re.compile(r"^\s*(?:[A-Za-z_][\w]*\.)*[A-Za-z_]\w*(?:Error|Exception)\b\s*(?::|$)", re.M)
FIGURE_TEXT = re.compile(r"^<Figure size \d+(?:\.\d+)?x\d+(?:\.\d+)? with \d+ Axes>$", re.M)


# --------------------------------------------------------------------------- pure logic (unit-tested)
def is_local_url(url: str, origin: str) -> bool:
    """True for a URL the book may load: the local server's origin, or data:/blob:/about:."""
    if url.startswith(LOCAL_SCHEMES):
        return True
    return url == origin or url.startswith(origin + "/")


def output_problems(outputs: list[dict]) -> list[str]:
    """Reasons from the cell outputs of a page: ``[{"kind": ..., "text": ...}, ...]``.

    ``kind`` is ``"traceback"`` (an error output), ``"stderr"``, or ``"other"`` (any other
    output: stdout stream, text/plain, HTML, ...).
    """
    reasons = []
    for i, out in enumerate(outputs):
        kind, text = out.get("kind", "other"), out.get("text", "")
        first = _line(text, last=TRACEBACK in text or kind == "traceback")
        if kind == "traceback":
            reasons.append(f"error output #{i + 1}: {first}")
        elif TRACEBACK in text:
            reasons.append(f"traceback in a {kind} output #{i + 1}: {first}")
        elif kind == "stderr" and (m := EXCEPTION_LINE.search(text)):
            reasons.append(f"exception in a stderr output #{i + 1}: {_line(text[m.start():])}")
        elif kind != "stderr" and FIGURE_TEXT.search(text.strip()):
            reasons.append(f"figure shown as text, not an image (output #{i + 1}): {text.strip()[:80]}")
    return reasons


def _line(text: str, last: bool = False) -> str:
    """The first non-blank line of ``text`` (the last one with ``last``: a traceback's names the exception)."""
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    return (lines[-1] if last else lines[0])[:160] if lines else ""


def find_pages(html: Path) -> list[Path]:
    """The book's pages under ``html``, relative to it, sorted (assets and Sphinx indexes left out)."""
    pages = []
    for p in sorted(html.rglob("*.html")):
        rel = p.relative_to(html)
        if rel.parts[0] in SKIP_DIRS or (len(rel.parts) == 1 and rel.name in SKIP_PAGES):
            continue
        pages.append(rel)
    return pages


def toc_pages(toc: Path) -> list[str]:
    """Every ``root``/``file`` of a Jupyter Book ``_toc.yml``, as ``path.html`` (suffix dropped)."""
    import yaml

    data = yaml.safe_load(toc.read_text(encoding="utf-8"))
    found: list[str] = []

    def walk(node) -> None:
        if isinstance(node, dict):
            for key in ("root", "file"):
                if isinstance(node.get(key), str):
                    found.append(re.sub(r"\.(md|ipynb|rst)$", "", node[key]) + ".html")
            for value in node.values():
                if isinstance(value, (list, dict)):
                    walk(value)
        elif isinstance(node, list):
            for item in node:
                walk(item)

    walk(data)
    return found


# --------------------------------------------------------------------------- local server
class _Handler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, format, *args):  # noqa: A002 - quiet: the checker reports itself
        pass


class LocalServer:
    """``http.server`` for one folder on 127.0.0.1 (free port) in a daemon thread."""

    def __init__(self, root: Path):
        handler = functools.partial(_Handler, directory=str(root))
        self.httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
        self.httpd.daemon_threads = True
        self.origin = f"http://127.0.0.1:{self.httpd.server_address[1]}"
        self.thread = threading.Thread(target=self.httpd.serve_forever, name="check-book-http", daemon=True)

    def __enter__(self) -> "LocalServer":
        self.thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()
        self.thread.join(timeout=10)


# --------------------------------------------------------------------------- the browser checks
#: The outputs of every code cell: myst-nb writes each output as a child of div.cell_output
#: (div.output.traceback for an error, div.output.stderr, div.output.stream, div.output.text_*,
#: images, rendered Markdown).
JS_OUTPUTS = """() => [...document.querySelectorAll('div.cell_output')].flatMap(c => [...c.children]).map(el => ({
  kind: el.matches('.traceback') ? 'traceback' : el.matches('.stderr') ? 'stderr' : 'other',
  text: el.textContent || ''}))"""

JS_RESOURCES = """() => {
  const out = [];
  const add = (el, url) => { if (url) out.push({tag: el.tagName.toLowerCase(), url: String(url)}); };
  document.querySelectorAll('script[src]').forEach(el => add(el, el.src));
  document.querySelectorAll('link[href]').forEach(el => {
    const rel = (el.getAttribute('rel') || '').toLowerCase();
    if (/stylesheet|preload|modulepreload|prefetch|preconnect|dns-prefetch|icon|manifest/.test(rel)) add(el, el.href);
  });
  document.querySelectorAll('img[src], iframe[src], source[src], video[src], audio[src], embed[src], track[src], input[type=image][src]')
    .forEach(el => add(el, el.src));
  document.querySelectorAll('img[srcset], source[srcset]').forEach(el =>
    el.getAttribute('srcset').split(',').forEach(part => {
      const u = part.trim().split(/\\s+/)[0]; if (u) add(el, new URL(u, document.baseURI).href); }));
  document.querySelectorAll('object[data]').forEach(el => add(el, el.data));
  return out;
}"""

JS_MATH = """async (timeoutMs) => {
  const els = [...document.querySelectorAll('.math')];
  const scripts = [...document.scripts].map(s => s.src).filter(s => /mathjax/i.test(s));
  if (!els.length) return {count: 0, scripts};
  const t0 = Date.now();
  while (!(window.MathJax && MathJax.startup && MathJax.startup.promise)) {
    if (Date.now() - t0 > timeoutMs) return {count: els.length, scripts, loaded: false};
    await new Promise(r => setTimeout(r, 100));
  }
  await Promise.race([MathJax.startup.promise, new Promise(r => setTimeout(r, Math.max(0, timeoutMs - (Date.now() - t0))))]);
  const bad = els.filter(el => !el.querySelector('mjx-container') && !el.closest('mjx-container'));
  return {count: els.length, scripts, loaded: true, version: MathJax.version || '',
          unrendered: bad.length, first: bad.length ? (bad[0].textContent || '').trim().slice(0, 80) : '',
          merror: document.querySelectorAll('mjx-merror').length};
}"""

JS_IMAGES = """async (timeoutMs) => {
  const imgs = [...document.images];
  imgs.forEach(i => { if (i.loading === 'lazy') i.loading = 'eager'; });
  const done = Promise.all(imgs.map(i => i.complete ? null : new Promise(r => {
    i.addEventListener('load', r, {once: true}); i.addEventListener('error', r, {once: true}); })));
  await Promise.race([done, new Promise(r => setTimeout(r, timeoutMs))]);
  return imgs.map(i => ({src: i.getAttribute('src') || '', complete: i.complete, w: i.naturalWidth}));
}"""

JS_IS_MESHCAT = """el => el.tagName === 'IFRAME' && (el.hasAttribute('srcdoc') && el.srcdoc.includes('MeshCat.Viewer')
                                            || !!el.closest('.i2f-animation'))"""

JS_CAPTURE = """() => ({time: Number(window.viewer.animator.time) || 0, png: window.viewer.capture_image()})"""

JS_VIEWER_STATE = """() => {
  const v = window.viewer;
  const canvas = document.querySelector('#meshcat-pane canvas') || document.querySelector('canvas');
  if (!v || !canvas) return {ready: false, viewer: !!v, canvas: !!canvas};
  let meshes = 0;
  if (v.scene) v.scene.traverse(o => { if (o.isMesh) meshes++; });
  const a = v.animator || {};
  let gl = false;
  try { gl = !!(v.renderer && v.renderer.getContext && v.renderer.getContext()); } catch (e) {}
  return {ready: true, viewer: true, canvas: true, gl, w: canvas.width, h: canvas.height, meshes,
          actions: (a.actions || []).length, playing: !!a.playing, time: Number(a.time) || 0,
          duration: Number(a.duration) || 0};
}"""


@dataclass
class PageResult:
    page: str
    reasons: list[str] = field(default_factory=list)
    info: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.reasons

    def line(self) -> str:
        info = f" ({', '.join(self.info)})" if self.info else ""
        if self.ok:
            return f"OK {self.page}{info}"
        return f"FAIL {self.page}: " + "; ".join(self.reasons) + info


def _dedupe(items: list[str], limit: int = 5) -> list[str]:
    seen: dict[str, int] = {}
    for it in items:
        seen[it] = seen.get(it, 0) + 1
    out = [k if n == 1 else f"{k} (x{n})" for k, n in seen.items()]
    return out[:limit] + ([f"... {len(out) - limit} more"] if len(out) > limit else [])


class Checker:
    def __init__(self, context, origin: str, timeout: float, anim_wait: float, shots: Path | None,
                 allow_console: list[str] = ()):
        self.context, self.origin = context, origin
        self.allow_console = [re.compile(p) for p in allow_console]
        self.allowed: list[str] = []
        self.timeout, self.anim_wait, self.shots = timeout, anim_wait, shots
        self.external: list[str] = []
        context.route("**/*", self._route)

    def _route(self, route) -> None:
        url = route.request.url
        if is_local_url(url, self.origin):
            route.continue_()
        else:  # never sent: the book must not depend on it
            self.external.append(url)
            route.abort("blockedbyclient")

    def check(self, rel: Path) -> PageResult:
        from playwright.sync_api import Error as PWError

        res = PageResult(rel.as_posix())
        deadline = time.monotonic() + self.timeout
        left_ms = lambda: max(1000.0, (deadline - time.monotonic()) * 1000)  # noqa: E731
        self.external, self.allowed = [], []
        console, bad_status, failed, sockets = [], [], [], []
        page = self.context.new_page()
        page.on("console", lambda m: self._console(console, f"console error: {m.text}") if m.type == "error" else None)
        page.on("pageerror", lambda e: self._console(console, f"uncaught exception: {e}"))
        page.on("response", lambda r: bad_status.append(f"HTTP {r.status} for {self._short(r.url)}")
                if r.status >= 400 else None)
        page.on("requestfailed", lambda r: failed.append(f"request failed ({r.failure}): {self._short(r.url)}")
                if is_local_url(r.url, self.origin) and not r.url.startswith(LOCAL_SCHEMES) else None)
        page.on("websocket", lambda ws: sockets.append(f"WebSocket to {ws.url}"))
        try:
            page.goto(f"{self.origin}/{rel.as_posix()}", wait_until="load", timeout=left_ms())
            self._check_outputs(page, res)
            self._check_math(page, res, left_ms)
            self._check_images(page, res, left_ms)
            self._check_animations(page, res, deadline, rel)
            for item in page.evaluate(JS_RESOURCES):
                if not is_local_url(item["url"], self.origin):
                    res.reasons.append(f"<{item['tag']}> points to a network address: {item['url'][:120]}")
            page.wait_for_timeout(300)  # late console messages and requests
        except PWError as err:
            res.reasons.append(f"browser error: {str(err).splitlines()[0][:200]}")
        # what the page did until now (closing it aborts requests still open: not the page's fault)
        res.reasons += [f"request to a network address (blocked): {u[:120]}" for u in _dedupe(list(self.external))]
        res.reasons += _dedupe(list(sockets)) + _dedupe(list(bad_status)) + _dedupe(list(failed)) + _dedupe(list(console))
        if self.allowed:
            res.info.append(f"{len(self.allowed)} allowed console errors")
        page.close()
        return res

    def _console(self, into: list[str], text: str) -> None:
        text = text.strip().splitlines()[0][:200] if text.strip() else text
        (self.allowed if any(p.search(text) for p in self.allow_console) else into).append(text)

    def _short(self, url: str) -> str:
        return url[len(self.origin):] if url.startswith(self.origin) else url[:120]

    def _check_outputs(self, page, res: PageResult) -> None:
        res.reasons += _dedupe(output_problems(page.evaluate(JS_OUTPUTS)))

    def _check_math(self, page, res: PageResult, left_ms) -> None:
        m = page.evaluate(JS_MATH, min(left_ms(), 60_000))
        if not m["count"]:
            return
        if not m["scripts"]:
            res.reasons.append(f"{m['count']} math elements but no MathJax script")
        for src in m["scripts"]:
            if not is_local_url(src, self.origin):
                res.reasons.append(f"MathJax not served locally: {src[:120]}")
        if not m.get("loaded"):
            res.reasons.append(f"MathJax did not start ({m['count']} math elements unrendered)")
            return
        if m["unrendered"]:
            res.reasons.append(f"{m['unrendered']} of {m['count']} math elements not rendered by MathJax "
                               f"(first: {m['first']!r})")
        if m["merror"]:
            res.reasons.append(f"{m['merror']} MathJax errors (mjx-merror)")
        res.info.append(f"{m['count']} math")

    def _check_images(self, page, res: PageResult, left_ms) -> None:
        imgs = page.evaluate(JS_IMAGES, min(left_ms(), 30_000))
        bad = [i["src"] for i in imgs if not (i["complete"] and i["w"] > 0)]
        res.reasons += [f"image not loaded: {src[:120]}" for src in _dedupe(bad)]
        if imgs:
            res.info.append(f"{len(imgs)} images")

    def _check_animations(self, page, res: PageResult, deadline: float, rel: Path) -> None:
        frames = [el for el in page.query_selector_all("iframe") if el.evaluate(JS_IS_MESHCAT)]
        took = []
        for k, el in enumerate(frames, 1):
            t = time.monotonic()
            why = self._check_animation(el, deadline, rel, k)
            took.append(f"{time.monotonic() - t:.0f}")
            if why:
                res.reasons.append(f"animation {k} of {len(frames)}: {why}")
        if frames:
            res.info.append(f"{len(frames)} animations ({' + '.join(took)} s)")

    def _check_animation(self, el, deadline: float, rel: Path, k: int) -> str | None:
        from playwright.sync_api import Error as PWError

        el.scroll_into_view_if_needed(timeout=max(1000, (deadline - time.monotonic()) * 1000))
        state: dict = {}
        while True:  # the lazy iframe loads once in view; the viewer applies its commands asynchronously
            try:
                frame = el.content_frame()
                state = frame.evaluate(JS_VIEWER_STATE) if frame else {}
            except PWError:  # navigating from about:blank to about:srcdoc
                state = {}
            if state.get("ready") and state.get("meshes") and state.get("actions") and state.get("duration"):
                break
            if time.monotonic() > deadline:
                if not state.get("ready"):
                    return ("no meshcat viewer within the timeout (" +
                            ", ".join(f"{key}: {state.get(key, False)}" for key in ("viewer", "canvas")) + ")")
                return (f"viewer without a loaded scene or animation within the timeout (meshes: "
                        f"{state.get('meshes')}, animation actions: {state.get('actions')}, "
                        f"duration: {state.get('duration')})")
            time.sleep(0.25)
        if not state.get("gl"):
            return "the canvas has no WebGL context"
        if not state.get("playing"):
            return f"the animation does not play (time {state['time']:.2f} of {state['duration']:.2f} s)"
        # Frames advance: the animation time moves and the viewer's own rendering of the current
        # frame (viewer.capture_image(): render, then the canvas as a PNG data URL) changes. Cheaper
        # than a page screenshot, which waits for a composited frame of software (SwiftShader) WebGL.
        frame = el.content_frame()
        first = frame.evaluate(JS_CAPTURE)
        self._save(rel, k, 0, first["png"])
        end = min(time.monotonic() + self.anim_wait, max(deadline, time.monotonic() + 1.0))
        changed_shot = changed_time = False
        while time.monotonic() < end and not (changed_shot and changed_time):
            time.sleep(0.5)
            cur = frame.evaluate(JS_CAPTURE)
            changed_time = changed_time or abs(cur["time"] - first["time"]) > 1e-6
            if not changed_shot and cur["png"] != first["png"]:
                changed_shot = True
                self._save(rel, k, 1, cur["png"])
        with contextlib.suppress(PWError):  # checked: stop its software rendering, which slows the next checks
            frame.evaluate("() => window.viewer.animator.pause()")
        if not changed_time:
            return f"the animation time stays at {first['time']:.3f} s"
        if not changed_shot:
            return f"the frames do not advance: the same image over {self.anim_wait:g} s"
        return None

    def _save(self, rel: Path, k: int, i: int, data_url: str) -> None:
        if self.shots is not None and data_url.startswith("data:image/png;base64,"):
            self.shots.mkdir(parents=True, exist_ok=True)
            name = f"{rel.with_suffix('').as_posix().replace('/', '__')}-anim{k}-{i}.png"
            (self.shots / name).write_bytes(base64.b64decode(data_url.split(",", 1)[1]))


def redirect_target(path: Path) -> str | None:
    """The target of a redirect-only page (``<meta http-equiv="Refresh" content="0; url=...">``), else None."""
    if path.stat().st_size > 2000:
        return None
    m = re.search(r'<meta\s+http-equiv="refresh"\s+content="\d+;\s*url=([^"]+)"', path.read_text("utf-8", "replace"), re.I)
    return m.group(1).strip() if m else None


def run(html: Path, toc: Path | None, timeout: float, anim_wait: float, executable: str,
        shots: Path | None, only: list[str], allow_console: list[str]) -> int:
    from playwright.sync_api import sync_playwright

    pages = find_pages(html)
    present = {p.as_posix() for p in pages}
    if only:
        pages = [p for p in pages if any(p.match(pat) or p.as_posix() == pat for pat in only)]
    results: list[PageResult] = []

    def report(r: PageResult) -> None:
        results.append(r)
        print(r.line(), flush=True)

    if toc is not None:
        for t in toc_pages(toc):
            if t not in present and (not only or t in only):
                report(PageResult(t, [f"page missing from the build (listed in {toc})"]))
    to_open = []
    for rel in pages:
        target = redirect_target(html / rel)
        if target is None:
            to_open.append(rel)
            continue
        dest = (html / rel).parent / target.split("#")[0]
        ok = "://" not in target and dest.resolve().is_file()
        report(PageResult(rel.as_posix(), [] if ok else [f"redirects to a missing page: {target}"],
                          [f"redirect to {target}"]))
    with LocalServer(html) as server, sync_playwright() as pw:
        # Playwright starts the browser with a fresh, empty --user-data-dir of its own (a
        # temporary folder it removes); every page gets a new context: a first-time reader.
        browser = pw.chromium.launch(executable_path=executable, headless=True, args=CHROMIUM_FLAGS)
        try:
            for rel in to_open:
                t = time.monotonic()
                context = browser.new_context(viewport={"width": 1280, "height": 900}, service_workers="block")
                try:
                    r = Checker(context, server.origin, timeout, anim_wait, shots, allow_console).check(rel)
                finally:
                    context.close()
                r.info.append(f"{time.monotonic() - t:.1f} s")
                report(r)
        finally:
            browser.close()
    failed = sum(not r.ok for r in results)
    passed = len(results) - failed
    print(f"{passed} passed, {failed} failed")
    return 0 if (failed == 0 and passed > 0) else 1


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description="Open every page of a built Jupyter Book in headless Chromium (served from 127.0.0.1) "
                    "and check: no error/traceback outputs or console errors, math rendered by a local "
                    "MathJax, every <img> loaded, every meshcat animation shows its viewer and advances, "
                    "no request to any network address. Prints 'OK page' or 'FAIL page: reasons' per page "
                    "and 'N passed, M failed'; exits 1 if anything failed.")
    ap.add_argument("--html", type=Path, default=Path("_build/smoke/_build/html"),
                    help="the built HTML folder (default: %(default)s, where `make check-book` builds)")
    ap.add_argument("--toc", type=Path, default=None,
                    help="a Jupyter Book _toc.yml: each of its files must have a page in --html")
    ap.add_argument("--timeout", type=float, default=240.0,
                    help="seconds allowed for each page, loading and all its checks (default: %(default)s)")
    ap.add_argument("--anim-wait", type=float, default=4.0,
                    help="seconds to wait for an animation's frames to change (default: %(default)s)")
    ap.add_argument("--chromium", default=CHROMIUM, help="the Chromium executable (default: %(default)s)")
    ap.add_argument("--screenshots", type=Path, default=None,
                    help="write the animation frames compared (the first, and the first that differs) "
                         "into this folder as PNG")
    ap.add_argument("--allow-console", action="append", default=[], metavar="REGEX",
                    help="a console error or uncaught exception matching this regular expression does not "
                         "fail the page (counted in its OK line); repeatable. For known upstream bugs only")
    ap.add_argument("pages", nargs="*", help="only these pages (paths relative to --html, or glob patterns)")
    args = ap.parse_args(argv)
    if not args.html.is_dir() or not find_pages(args.html):
        print(f"check_book: no built book in {args.html} (build it first: make check-book)", file=sys.stderr)
        print("0 passed, 1 failed")
        return 1
    if not Path(args.chromium).is_file():
        print(f"check_book: {args.chromium} not found (Debian's chromium package: make chromium)", file=sys.stderr)
        return 2
    if args.toc is not None and not args.toc.is_file():
        print(f"check_book: no table of contents {args.toc}", file=sys.stderr)
        return 2
    return run(args.html.resolve(), args.toc, args.timeout, args.anim_wait, args.chromium, args.screenshots,
               args.pages, args.allow_console)


if __name__ == "__main__":
    sys.exit(main())
