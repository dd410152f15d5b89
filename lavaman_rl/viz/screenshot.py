"""A PNG of a Rerun recording (``.rrd``) as the Rerun web viewer opens it, rendered in headless Chromium.

    from lavaman_rl.viz.screenshot import screenshot
    screenshot("runs/main_job/rollouts_lavaman.rrd", "docs/img/rollouts.png", width=1280, height=800)

How: the ``rerun`` executable of the installed ``rerun-sdk`` (0.23.x) loads the file and serves it
together with its web viewer on 127.0.0.1 (``rerun --serve-web --bind 127.0.0.1``: a gRPC proxy on one
port, the viewer's page on another; the page's ``?url=rerun+http://127.0.0.1:<port>/proxy`` points the
viewer at the proxy). Chromium runs headless (software rendering: SwiftShader through ANGLE) and is
driven over the DevTools protocol on a pipe (``--remote-debugging-pipe``: no port, no extra Python
package). The page is polled until the viewer has started, holds the recording, and its time range on
every sequence timeline of the file (``step``, ``log_tick``, ...) equals the file's, so the whole file
has arrived; the viewer is paused at the chosen time (default: the last time of the viewer's timeline,
where it stops after loading), and screenshots are taken until two in a row are equal (the views have
rendered). The PNG is written atomically.

Nothing leaves the machine: both servers bind to 127.0.0.1, Chromium resolves no other host, and the
viewer's usage analytics are switched off in a private configuration directory.

Errors name the bad input: a missing, empty or undecodable ``.rrd`` (``FileNotFoundError`` /
``ValueError``, checked before anything starts), a missing Chromium (``FileNotFoundError`` with the
install command), a viewer that panicked or did not finish within ``timeout`` (``ScreenshotError``
with the last state seen and the tails of Chromium's and the server's logs).
"""

from __future__ import annotations

import base64
import fcntl
import json
import os
import select
import shutil
import signal
import socket
import subprocess
import tempfile
import time
import urllib.parse
from dataclasses import dataclass, field
from pathlib import Path

from lavaman_rl.atomic import atomic_write

__all__ = ["ScreenshotError", "RecordingSummary", "check_recording", "find_chromium", "png_size", "screenshot",
           "INSTALL_CHROMIUM", "PANELS"]

INSTALL_CHROMIUM = "sudo apt-get install -y chromium"
CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
PANELS = ("default", "collapsed", "hidden")  # the viewer's side and time panels as opened / collapsed / hidden
_VIEWER_PANELS = ("blueprint", "selection", "time")


class ScreenshotError(RuntimeError):
    """The viewer or the browser failed: panicked, exited, or did not finish loading in time."""


@dataclass
class RecordingSummary:
    """What a ``.rrd`` holds: ``ranges`` maps each sequence timeline to its ``(min, max)``;
    ``timelines`` lists every timeline (sequence and temporal)."""

    path: Path
    ranges: dict[str, tuple[int, int]] = field(default_factory=dict)
    timelines: list[str] = field(default_factory=list)


# -- inputs ----------------------------------------------------------------------------------------
def check_recording(path: str | os.PathLike) -> RecordingSummary:
    """Read ``path`` with ``rerun.dataframe``: ``FileNotFoundError`` if it is missing, ``ValueError`` if it
    is empty, not a Rerun recording (undecodable) or holds no logged data."""
    import pyarrow as pa
    import pyarrow.compute as pc
    import rerun as rr

    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"recording {str(p)!r} does not exist")
    if not p.is_file():
        raise ValueError(f"recording {str(p)!r} is not a file")
    if p.stat().st_size == 0:
        raise ValueError(f"recording {str(p)!r} is empty (0 bytes)")
    try:
        rec = rr.dataframe.load_recording(str(p))
    except Exception as e:  # rerun raises RuntimeError("couldn't decode ...") and others
        raise ValueError(f"recording {str(p)!r} is corrupt: not a readable Rerun .rrd ({e})") from e
    schema = rec.schema()
    data = [c for c in schema.component_columns() if not c.entity_path.startswith("/__")]
    if not data:
        raise ValueError(f"recording {str(p)!r} holds no logged data (truncated, or a blueprint only?)")
    out = RecordingSummary(p)
    for ic in schema.index_columns():
        out.timelines.append(ic.name)
        col = rec.view(index=ic.name, contents="/**").select(ic.name).read_all().column(0)
        if pa.types.is_integer(col.type) and len(col) and col.null_count < len(col):
            out.ranges[ic.name] = (int(pc.min(col).as_py()), int(pc.max(col).as_py()))
    return out


def find_chromium(path: str | os.PathLike | None = None) -> str:
    """The Chromium executable: ``path``, else ``$LAVAMAN_CHROMIUM``, else the first of
    ``CHROMIUM_NAMES`` on ``PATH``; ``FileNotFoundError`` saying how to install it."""
    given = path or os.environ.get("LAVAMAN_CHROMIUM")
    if given:
        if not (Path(given).is_file() and os.access(given, os.X_OK)):
            raise FileNotFoundError(f"chromium {str(given)!r} is not an executable file")
        return str(given)
    for name in CHROMIUM_NAMES:
        found = shutil.which(name)
        if found:
            return found
    raise FileNotFoundError(f"no Chromium found (looked for {', '.join(CHROMIUM_NAMES)} on PATH); on Debian/Ubuntu "
                            f"install it with `{INSTALL_CHROMIUM}`, or pass its path (--chromium / LAVAMAN_CHROMIUM)")


def rerun_executable() -> Path:
    """The ``rerun`` binary shipped in the ``rerun-sdk`` wheel (``rerun_cli/rerun``)."""
    import rerun_cli

    exe = Path(rerun_cli.__file__).parent / "rerun"
    if not exe.is_file():
        raise FileNotFoundError(f"the rerun-sdk wheel has no viewer executable at {exe}")
    return exe


def png_size(data: bytes) -> tuple[int, int]:
    """``(width, height)`` from a PNG's IHDR chunk."""
    if data[:8] != b"\x89PNG\r\n\x1a\n" or data[12:16] != b"IHDR":
        raise ValueError("not a PNG")
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


# -- processes -------------------------------------------------------------------------------------
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _tail(path: Path, n: int = 25) -> str:
    try:
        lines = path.read_text(errors="replace").splitlines()
    except OSError:
        return "(no log)"
    keep = [ln for ln in lines if "dbus" not in ln.lower()]  # headless Chromium logs a bus error per call
    return "\n".join(keep[-n:]) or "(empty)"


def _stop(proc: subprocess.Popen | None) -> None:
    """End ``proc`` and the process group it leads (started with ``start_new_session``)."""
    if proc is None or proc.poll() is not None:
        return
    try:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(10)
    except (ProcessLookupError, subprocess.TimeoutExpired):
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait(10)


class DevTools:
    """The Chrome DevTools protocol over ``--remote-debugging-pipe``: Chromium reads NUL-terminated JSON
    commands on fd 3 and writes replies and events on fd 4."""

    def __init__(self, argv: list[str], log):
        to_r, self._w = os.pipe()
        self._r, from_w = os.pipe()

        def child_fds():  # in the child: the pipe ends become fds 3 and 4, via copies at >= 10 so none clobbers
            r, w = fcntl.fcntl(to_r, fcntl.F_DUPFD, 10), fcntl.fcntl(from_w, fcntl.F_DUPFD, 10)
            os.dup2(r, 3)
            os.dup2(w, 4)

        try:
            self.proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=log, stderr=log, close_fds=False,
                                         preexec_fn=child_fds, start_new_session=True)
        finally:
            os.close(to_r)
            os.close(from_w)
        self._buf, self._id = b"", 0

    def call(self, method: str, params: dict | None = None, session: str | None = None, timeout: float = 60.0) -> dict:
        self._id += 1
        msg = {"id": self._id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        try:
            os.write(self._w, json.dumps(msg).encode() + b"\0")
        except BrokenPipeError as e:
            raise ScreenshotError(f"chromium exited (code {self.proc.poll()}) before {method}") from e
        end = time.monotonic() + timeout
        while True:
            while b"\0" in self._buf:
                raw, self._buf = self._buf.split(b"\0", 1)
                reply = json.loads(raw)
                if reply.get("id") == self._id:
                    if "error" in reply:
                        raise ScreenshotError(f"DevTools {method}: {reply['error']}")
                    return reply.get("result", {})
            left = end - time.monotonic()
            if left <= 0:
                raise ScreenshotError(f"DevTools {method}: no reply within {timeout:.0f} s")
            ready, _, _ = select.select([self._r], [], [], min(left, 1.0))
            if ready:
                chunk = os.read(self._r, 1 << 20)
                if not chunk:
                    raise ScreenshotError(f"chromium exited (code {self.proc.poll()}) during {method}")
                self._buf += chunk

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.call("Browser.close", timeout=10)
                self.proc.wait(10)
            except (ScreenshotError, subprocess.TimeoutExpired):
                pass
        _stop(self.proc)
        for fd in (self._w, self._r):
            try:
                os.close(fd)
            except OSError:
                pass


# Before any page script: keep the viewer's WebHandle (the page's own `window._handle` ends up undefined).
# `wasm_bindgen` exists once re_viewer.js ran; its Wasm is instantiated before any WebHandle is made.
_HOOK = """(() => {
  const instantiate = WebAssembly.instantiate;
  WebAssembly.instantiate = function (...args) {
    try {
      const proto = wasm_bindgen.WebHandle.prototype;
      if (!proto.__lavamanKeep) {
        const start = proto.start;
        proto.start = function (canvas) { window.__lavamanViewer = this; return start.call(this, canvas); };
        proto.__lavamanKeep = true;
      }
    } catch (e) { window.__lavamanHookError = String(e); }
    return instantiate.apply(this, args);
  };
})();"""

_STATE = """((timelines) => {
  const h = window.__lavamanViewer;
  if (!h) return {state: 'starting', page: document.readyState, hook_error: window.__lavamanHookError || null,
                  text: (document.getElementById('center_text') || {}).innerText || ''};
  if (h.has_panicked()) return {state: 'panicked', message: h.panic_message()};
  const rid = h.get_active_recording_id();
  if (!rid) return {state: 'no recording yet'};
  const ranges = {};
  for (const t of timelines) ranges[t] = h.get_timeline_time_range(rid, t) || null;
  const tl = h.get_active_timeline(rid);
  return {state: 'recording', rid, timeline: tl || null, ranges,
          time: tl ? (h.get_time_for_timeline(rid, tl) ?? null) : null};
})"""


def _loaded(state: dict, want: dict[str, tuple[int, int]]) -> bool:
    if state.get("state") != "recording":
        return False
    got = state.get("ranges") or {}
    return all(got.get(t) and (got[t].get("min"), got[t].get("max")) == rng for t, rng in want.items())


# -- the screenshot --------------------------------------------------------------------------------
def screenshot(rrd: str | os.PathLike, png: str | os.PathLike, width: int = 1280, height: int = 800,
               timeout: float = 300.0, timeline: str | None = None, at: int | None = None, panels: str = "default",
               chromium: str | os.PathLike | None = None, poll: float = 2.0, progress: bool = True) -> dict:
    """Render ``rrd`` in the Rerun web viewer and write a ``width`` x ``height`` PNG to ``png``.

    ``timeline``: the timeline to show (default: the one the viewer opens; for the project's files
    ``step``); ``at``: a time on ``timeline`` (a sequence value; default: the timeline's last);
    ``panels``: the viewer's blueprint, selection and time panels as opened (``"default"``),
    ``"collapsed"`` or ``"hidden"``;
    ``timeout``: seconds for the whole run (software rendering of a large recording can take minutes).
    Returns ``{"png", "seconds", "load_seconds", "timeline", "time", "width", "height"}``."""
    t0 = time.monotonic()
    info = check_recording(rrd)
    if not (100 <= int(width) <= 8192 and 100 <= int(height) <= 8192):
        raise ValueError(f"width x height: expected 100 ... 8192 pixels each, got {width} x {height}")
    if timeout <= 0:
        raise ValueError(f"timeout: expected > 0 seconds, got {timeout}")
    if panels not in PANELS:
        raise ValueError(f"panels: expected one of {PANELS}, got {panels!r}")
    if timeline is not None and timeline not in info.timelines:
        raise ValueError(f"timeline {timeline!r} is not in {str(info.path)!r}; it has {info.timelines}")
    if at is not None and timeline is None:
        raise ValueError(f"at={at}: name the timeline it is a time on (one of {sorted(info.ranges)})")
    if at is not None and timeline not in info.ranges:
        raise ValueError(f"at={at}: timeline {timeline!r} is not a sequence timeline; sequence timelines: "
                         f"{sorted(info.ranges)}")
    png = Path(png)
    if png.suffix.lower() != ".png" or png.is_dir():
        raise ValueError(f"output {str(png)!r}: expected a .png file path")
    exe, browser = rerun_executable(), find_chromium(chromium)
    deadline = t0 + float(timeout)
    work = Path(tempfile.mkdtemp(prefix="lavaman_screenshot_"))
    server = tools = None
    server_log, browser_log = work / "rerun.log", work / "chromium.log"
    env = {**os.environ, "XDG_CONFIG_HOME": str(work / "config"), "XDG_DATA_HOME": str(work / "data"),
           "XDG_CACHE_HOME": str(work / "cache"), "HOME": str(work)}
    state: dict = {"state": "not started"}

    def failure(what: str) -> ScreenshotError:
        return ScreenshotError(
            f"{what} ({str(info.path)!r}; last viewer state: {json.dumps(state)[:600]})\n"
            f"--- chromium log (tail) ---\n{_tail(browser_log)}\n--- rerun server log (tail) ---\n{_tail(server_log)}")

    try:
        subprocess.run([str(exe), "analytics", "disable"], env=env, check=True, capture_output=True, timeout=60)
        grpc_port, web_port = _free_port(), _free_port()
        with open(server_log, "wb") as log:
            server = subprocess.Popen(
                [str(exe), "--serve-web", "--bind", "127.0.0.1", "--port", str(grpc_port), "--web-viewer-port",
                 str(web_port), "--hide-welcome-screen", str(info.path.resolve())],
                stdin=subprocess.DEVNULL, stdout=log, stderr=log, env=env, start_new_session=True)
        while True:  # the page's port accepts connections once the server is up
            if server.poll() is not None:
                raise failure(f"the rerun server exited with code {server.returncode}")
            try:
                socket.create_connection(("127.0.0.1", web_port), timeout=1).close()
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise failure(f"the rerun server did not listen on 127.0.0.1:{web_port} within {timeout:.0f} s")
                time.sleep(0.2)

        proxy = f"rerun+http://127.0.0.1:{grpc_port}/proxy"
        url = f"http://127.0.0.1:{web_port}/?url={urllib.parse.quote(proxy, safe='')}&hide_welcome_screen&persist=0"
        argv = [browser, "--headless", "--no-sandbox", "--remote-debugging-pipe", f"--user-data-dir={work / 'profile'}",
                "--use-angle=swiftshader", "--enable-unsafe-swiftshader", f"--window-size={width},{height}",
                "--hide-scrollbars", "--no-first-run", "--no-default-browser-check", "--disable-background-networking",
                "--disable-component-update", "--disable-sync", "--mute-audio",
                "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1", "about:blank"]
        with open(browser_log, "wb") as log:
            tools = DevTools(argv, log)
        targets = tools.call("Target.getTargets")["targetInfos"]
        pages = [t for t in targets if t.get("type") == "page"]
        if not pages:
            raise failure("chromium opened no page")
        session = tools.call("Target.attachToTarget", {"targetId": pages[0]["targetId"], "flatten": True})["sessionId"]
        tools.call("Emulation.setDeviceMetricsOverride",
                   {"width": int(width), "height": int(height), "deviceScaleFactor": 1, "mobile": False}, session)
        tools.call("Page.enable", {}, session)
        tools.call("Page.addScriptToEvaluateOnNewDocument", {"source": _HOOK}, session)
        tools.call("Page.navigate", {"url": url}, session)

        def left() -> float:  # a busy page (the viewer ingesting a large file) may answer late
            return max(10.0, deadline - time.monotonic())

        def evaluate(expr: str):
            r = tools.call("Runtime.evaluate", {"expression": expr, "returnByValue": True}, session, timeout=left())
            if "exceptionDetails" in r:
                raise failure(f"viewer script failed: {r['exceptionDetails'].get('text')}: "
                              f"{r.get('result', {}).get('description', '')}")
            return r.get("result", {}).get("value")

        from tqdm import tqdm

        bar = tqdm(total=None, desc=f"screenshot {info.path.name}", disable=not progress, dynamic_ncols=True,
                   bar_format="{desc}: {elapsed} {postfix}")
        load_seconds = None
        try:
            while True:  # 1) the viewer holds the whole recording
                if tools.proc.poll() is not None:
                    raise failure(f"chromium exited with code {tools.proc.returncode}")
                if server.poll() is not None:
                    raise failure(f"the rerun server exited with code {server.returncode}")
                state = evaluate(f"{_STATE}({json.dumps(sorted(info.ranges))})") or {}
                bar.set_postfix_str(state.get("state", "?"))
                if state.get("state") == "panicked":
                    raise failure(f"the viewer panicked: {state.get('message')}")
                if _loaded(state, info.ranges):
                    load_seconds = time.monotonic() - t0
                    break
                if time.monotonic() > deadline:
                    raise failure(f"the viewer did not finish loading the recording within {timeout:.0f} s")
                time.sleep(poll)
            rid = state["rid"]
            show = timeline or state.get("timeline")
            h = "window.__lavamanViewer"
            evaluate(f"{h}.set_playing({json.dumps(rid)}, false)")
            if timeline is not None:
                evaluate(f"{h}.set_active_timeline({json.dumps(rid)}, {json.dumps(timeline)})")
            when = at if at is not None else (info.ranges[show][1] if show in info.ranges else None)
            if when is not None:
                evaluate(f"{h}.set_time_for_timeline({json.dumps(rid)}, {json.dumps(show)}, {int(when)})")
            if panels != "default":
                for panel in _VIEWER_PANELS:
                    evaluate(f"{h}.override_panel_state({json.dumps(panel)}, {json.dumps(panels)})")
            previous, shots = None, 0
            while True:  # 2) the views have rendered: two screenshots in a row are equal
                time.sleep(poll)
                shot = tools.call("Page.captureScreenshot", {"format": "png"}, session, timeout=left())["data"]
                shots += 1
                bar.set_postfix_str(f"rendering (screenshot {shots})")
                if shot == previous:
                    break
                previous = shot
                if time.monotonic() > deadline:
                    raise failure(f"the viewer's picture did not settle within {timeout:.0f} s ({shots} screenshots)")
            state = evaluate(f"{_STATE}({json.dumps(sorted(info.ranges))})") or state
        finally:
            bar.close()
        data = base64.b64decode(shot)
        if png_size(data) != (int(width), int(height)):
            raise failure(f"chromium returned a {png_size(data)} screenshot, {width} x {height} was asked for")
        atomic_write(png, lambda tmp: Path(tmp).write_bytes(data))
        return {"png": str(png), "seconds": time.monotonic() - t0, "load_seconds": load_seconds,
                "timeline": state.get("timeline"), "time": state.get("time"),
                "width": int(width), "height": int(height)}
    finally:
        if tools is not None:
            tools.close()
        _stop(server)
        shutil.rmtree(work, ignore_errors=True)
