"""Headless Chromium, driven by Playwright: :func:`screenshot_html` renders a page (a replay, the live
plots) and captures it once a JavaScript condition holds (:func:`meshcat_drawn`);
:func:`screenshot_sequence` captures several states of one page load (:func:`meshcat_at_time`:
a replay paused at a time)."""
from __future__ import annotations

import asyncio
import concurrent.futures
import json
import shutil
import time
import urllib.parse
from pathlib import Path
from typing import Optional, Sequence

from .server import is_loopback_host

def find_chromium() -> Optional[str]:
    """Path of a Chromium executable (Debian's /usr/bin/chromium first), or None."""
    for p in ("/usr/bin/chromium", "/usr/bin/chromium-browser"):
        if Path(p).is_file():
            return p
    return shutil.which("chromium") or shutil.which("chromium-browser")


CHROMIUM_ARGS = ("--no-sandbox", "--disable-gpu", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                 "--disable-quic", "--no-first-run", "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--disable-dev-shm-usage", "--hide-scrollbars")
"""Flags of the headless Chromium (besides Playwright's own --headless, --remote-debugging-pipe and a
fresh --user-data-dir): software WebGL (SwiftShader), no GPU, no background network traffic."""

# Runs before the page's own scripts: counts the page's fetch() calls and body reads still in flight.
# Meshcat's StaticHtml loads every command as fetch("data:...").then(arrayBuffer).then(handle): between
# two tasks (when a condition is evaluated) pending == 0 means every command has been handled.
_FETCH_TRACKER = """
(() => {
  if (window.__magdrake) return;
  const s = window.__magdrake = {pending: 0, started: 0};
  const track = (p) => { s.pending++; s.started++; return p.finally(() => { s.pending--; }); };
  const f = window.fetch;
  window.fetch = function(...a) { return track(f.apply(this, a)); };
  for (const m of ["arrayBuffer", "blob", "json", "text", "formData"]) {
    const g = Response.prototype[m];
    if (g) Response.prototype[m] = function(...a) { return track(g.apply(this, a)); };
  }
})();
"""

_MESHCAT_DRAWN = """
(() => {
  const paths = %(paths)s, animation = %(animation)s, minPixels = %(min_pixels)d;
  const w = window.__magdrake;
  if (w && w.pending > 0) return `${w.pending} of the page's ${w.started} fetch() calls still in flight`;
  if (typeof viewer === "undefined" || !viewer || !viewer.scene_tree || !viewer.renderer)
    return "no Meshcat viewer on the page (global 'viewer')";
  const missing = [];
  for (const p of paths) {
    let node = viewer.scene_tree;
    for (const name of p.split("/").filter(Boolean)) node = node && node.children[name];
    let n = 0;
    if (node) node.object.traverse((o) => {
      const pos = o.geometry && o.geometry.attributes && o.geometry.attributes.position;
      if ((o.isMesh || o.isLine || o.isPoints) && pos && pos.count > 0) n++;
    });
    if (!n) missing.push(p);
  }
  if (missing.length) return "no geometry in the Meshcat scene tree at " + missing.join(", ");
  if (animation && !(viewer.animator && viewer.animator.duration > 0)) return "no Meshcat animation loaded";
  const r = viewer.renderer;
  if (!(r.info.render.frame > 0)) return "the viewer has not drawn a frame yet";
  const gl = r.getContext(), W = gl.drawingBufferWidth, H = gl.drawingBufferHeight;
  if (!(W > 0 && H > 0)) return "the WebGL canvas has no size";
  const read = () => {
    const b = new Uint8Array(W * H * 4);
    gl.readPixels(0, 0, W, H, gl.RGBA, gl.UNSIGNED_BYTE, b);
    return b;
  };
  // The background alone (every other top-level node hidden), then the whole scene; read back in
  // this task, before the canvas is composited (preserveDrawingBuffer is false).
  const hidden = [];
  for (const [name, node] of Object.entries(viewer.scene_tree.children))
    if (name !== "Background" && node.object.visible) { node.object.visible = false; hidden.push(node.object); }
  let bg;
  try { r.render(viewer.scene, viewer.camera); bg = read(); }
  finally { for (const o of hidden) o.visible = true; }
  r.render(viewer.scene, viewer.camera);
  const px = read();
  viewer.set_dirty();
  let differ = 0;
  for (let i = 0; i < px.length; i += 4)
    if (Math.abs(px[i] - bg[i]) + Math.abs(px[i + 1] - bg[i + 1]) + Math.abs(px[i + 2] - bg[i + 2]) > 24) differ++;
  if (differ < minPixels)
    return `the WebGL canvas differs from the bare background in ${differ} pixels (< ${minPixels})`;
  return true;
})()
"""


def meshcat_drawn(paths: Sequence[str] = (), *, animation: bool = False, min_pixels: int = 200) -> str:
    """A JavaScript condition (for :func:`screenshot_html`) that a Meshcat page has drawn its scene.

    True once: no fetch() of the page is in flight (StaticHtml's embedded commands are all
    handled); the global ``viewer`` exists; every path in ``paths`` (e.g.
    "/drake/illustration/capsule") holds geometry with vertices in the viewer's scene tree (meshes
    parsed); with ``animation``, an animation is loaded; the viewer has drawn a frame; and the WebGL
    canvas, drawn now, differs from the bare background (every top-level node but "Background"
    hidden) in at least ``min_pixels`` pixels (the grid and axes of an empty scene do). Otherwise
    it evaluates to a sentence saying what is missing.
    """
    return _MESHCAT_DRAWN % {"paths": json.dumps([str(p) for p in paths]),
                             "animation": "true" if animation else "false", "min_pixels": int(min_pixels)}


def meshcat_at_time(t: float, paths: Sequence[str] = (), *, min_pixels: int = 200) -> str:
    """A condition for :func:`screenshot_sequence`: once :func:`meshcat_drawn` (``paths``, with an
    animation) holds, pause the replay's animation and seek it to ``t`` s (clamped to its
    duration), then answer true on a later poll (after the viewer has redrawn)."""
    key = json.dumps(f"seek_{float(t)!r}")
    return ("(() => { const a = %s; if (a !== true) return a; const s = window.__magdrake_seek = "
            "window.__magdrake_seek || {}; const k = %s; if (s[k] === undefined) { viewer.animator.pause(); "
            "viewer.animator.seek(%r); viewer.set_dirty(); s[k] = viewer.renderer.info.render.frame; "
            "return 'seeking the animation'; } if (viewer.renderer.info.render.frame <= s[k] + 1) "
            "{ viewer.set_dirty(); return 'redrawing after the seek'; } return true; })()"
            % (meshcat_drawn(paths, animation=True, min_pixels=min_pixels), key, float(t)))


def screenshot_html(url: str, png, *, wait_for: str | None = None, window=(1280, 800), timeout: float = 180.0,
                    wait_timeout: float | None = None, poll: float = 0.25, chromium: str | None = None) -> Path:
    """Render ``url`` (``file://...`` or ``http://127.0.0.1...``) in headless Chromium and save a PNG.

    Chromium (Debian's, or ``chromium``) is driven by Playwright over a pipe (no debugging port),
    with :data:`CHROMIUM_ARGS` (software WebGL) and a fresh profile; requests to any host but
    loopback are aborted. After the page's load event, the JavaScript expression ``wait_for`` (or
    a function's source) is evaluated in the page every ``poll`` s until it is ``true`` (any other value, e.g. a sentence saying what is
    missing, means "not yet"), then the ``window`` (width, height) viewport is captured. ``wait_for``
    defaults to :func:`meshcat_drawn` () (a Meshcat page with its scene drawn); pass "true" for any
    other page. The wait is for a condition, not a time, so a slow (loaded) machine only takes longer.

    ``timeout`` (s) bounds the whole run (start, load, wait, capture); ``wait_timeout`` (s) bounds
    the wait for the condition alone (default: what is left of ``timeout``). Raises FileNotFoundError without Chromium, ImportError
    without Playwright, RuntimeError naming the step that did not finish in time (for the
    condition: its last answer and the page's errors). Callable from a running asyncio loop
    (e.g. a notebook): the browser is then driven from a worker thread.
    """
    exe = chromium or find_chromium()
    if exe is None:
        raise FileNotFoundError("screenshot_html: Chromium not found (apt-get install chromium)")
    pngs, _ = screenshot_sequence(url, [(meshcat_drawn() if wait_for is None else wait_for, png)], window=window,
                                  timeout=timeout, wait_timeout=wait_timeout, poll=poll, chromium=exe)
    return pngs[0]


def screenshot_sequence(url: str, steps: Sequence, *, evaluate: str | None = None, window=(1280, 800),
                        timeout: float = 180.0, wait_timeout: float | None = None, poll: float = 0.25,
                        chromium: str | None = None) -> tuple[list, object]:
    """Several screenshots of one page load: for each ``(wait_for, png)`` of ``steps`` in turn, wait
    until the JavaScript condition holds (as :func:`screenshot_html`; a condition may change the page,
    e.g. seek a Meshcat animation, and answer true once it has been drawn), then capture ``png``.
    ``evaluate``: a JavaScript expression evaluated after the last capture, its (JSON) value
    returned. Returns ``(png paths, value or None)``; ``timeout`` bounds the whole run and
    ``wait_timeout`` each wait. Errors as :func:`screenshot_html`."""
    exe = chromium or find_chromium()
    if exe is None:
        raise FileNotFoundError("screenshot_html: Chromium not found (apt-get install chromium)")
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError as e:
        raise ImportError("screenshot_html needs Playwright for Python (pip install playwright; it uses "
                          "the system Chromium and downloads no browser)") from e
    todo = []
    for wait_for, png in steps:
        png = Path(png).resolve()
        png.parent.mkdir(parents=True, exist_ok=True)
        if png.exists():
            png.unlink()
        todo.append((str(wait_for), png))
    args = (url, todo, evaluate, (int(window[0]), int(window[1])), float(timeout),
            None if wait_timeout is None else float(wait_timeout), float(poll), exe)
    try:
        asyncio.get_running_loop()
    except RuntimeError:
        return _screenshot(*args)
    with concurrent.futures.ThreadPoolExecutor(1) as pool:  # Playwright's sync API refuses a running loop
        return pool.submit(_screenshot, *args).result()


def _allow_loopback_only(route):
    host = (urllib.parse.urlsplit(route.request.url).hostname or "")
    if is_loopback_host(host):
        route.continue_()
    else:
        route.abort("blockedbyclient")


def _condition_recording_answer(wait_for: str, answer: bool | None = False) -> str:
    """A page function evaluating the expression ``wait_for`` (called, if it is a function): true when
    that is ``true`` or, with ``answer``, the answer as a (never empty) string; ``answer=None``: the
    value itself."""
    ret = ("a" if answer is None else "'answer: ' + String(a)") if answer is not False else "a === true"
    return ("() => { let a; try { a = (%s); if (typeof a === 'function') a = a(); } "
            "catch (e) { a = 'the condition threw: ' + e; } return %s; }" % (wait_for, ret))


def _screenshot(url, steps, evaluate, window, timeout, wait_timeout, poll, exe) -> tuple[list, object]:
    from playwright.sync_api import Error as PlaywrightError
    from playwright.sync_api import sync_playwright

    t0 = time.monotonic()
    deadline = t0 + timeout

    def left_ms() -> float:
        return max(1.0, 1e3 * (deadline - time.monotonic()))

    def fail(step: str, detail: str = ""):
        return RuntimeError(f"screenshot_html: {step} within {time.monotonic() - t0:.1f} s "
                            f"(timeout={timeout} s) for {url}" + (f": {detail}" if detail else ""))

    errors: list[str] = []
    with sync_playwright() as pw:
        try:
            browser = pw.chromium.launch(executable_path=exe, headless=True, args=list(CHROMIUM_ARGS),
                                         timeout=left_ms(), handle_sigint=False, handle_sigterm=False,
                                         handle_sighup=False)
        except PlaywrightError as e:
            raise fail("Chromium did not start", str(e).splitlines()[0]) from None
        try:
            context = browser.new_context(viewport={"width": window[0], "height": window[1]}, device_scale_factor=1)
            context.add_init_script(_FETCH_TRACKER)
            context.route(lambda u: u.startswith(("http:", "https:")), _allow_loopback_only)
            page = context.new_page()
            page.on("pageerror", lambda e: errors.append(f"page error: {e}"))
            page.on("console", lambda m: errors.append(f"console.{m.type}: {m.text}") if m.type == "error" else None)
            try:
                page.goto(url, wait_until="load", timeout=left_ms())
            except PlaywrightError as e:
                raise fail("the page did not load", str(e).splitlines()[0]) from None
            for wait_for, png in steps:
                _wait_and_capture(page, wait_for, png, wait_timeout, poll, left_ms, fail, errors)
            value = None
            if evaluate is not None:
                try:
                    value = page.evaluate(_condition_recording_answer(evaluate, answer=None))
                except PlaywrightError as e:
                    raise fail("the evaluate expression failed", str(e).splitlines()[0]) from None
        finally:
            browser.close()
    for _, png in steps:
        if not png.is_file():
            raise RuntimeError(f"screenshot_html: no screenshot written to {png}")
    return [png for _, png in steps], value


def _wait_and_capture(page, wait_for, png, wait_timeout, poll, left_ms, fail, errors):
    from playwright.sync_api import Error as PlaywrightError
    from playwright.sync_api import TimeoutError as PlaywrightTimeoutError

    wait_ms = left_ms() if wait_timeout is None else min(left_ms(), max(1.0, 1e3 * wait_timeout))
    try:  # polled in the page; the time limit is kept by Playwright's driver even if the page hangs
        page.wait_for_function(_condition_recording_answer(wait_for), polling=max(1.0, 1e3 * poll),
                               timeout=wait_ms)
    except PlaywrightError as e:
        try:  # the condition's answer now (once more, so there is one even if no poll had finished)
            answer = page.wait_for_function(_condition_recording_answer(wait_for, answer=True),
                                            timeout=max(30_000.0, left_ms())).json_value()
        except PlaywrightError:
            answer = "(the page did not answer)"
        detail = f"last {answer}"
        if not isinstance(e, PlaywrightTimeoutError):
            detail += f"; {str(e).splitlines()[0]}"
        if errors:
            detail += "; " + "; ".join(errors[-5:])
        raise fail("the wait_for condition was not met", detail) from None
    try:
        page.screenshot(path=str(png), type="png", timeout=left_ms())
    except PlaywrightError as e:
        raise fail("the screenshot was not taken", str(e).splitlines()[0]) from None
