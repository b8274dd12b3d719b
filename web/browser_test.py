#!/usr/bin/env python3
"""The browser test: serve web/www on 127.0.0.1, open the kernel self-check
and the predict page in headless Chromium (WebGPU on SwiftShader), read their
results back over the DevTools protocol, and save a screenshot.

    python3 web/browser_test.py [--www web/www] [--screenshot docs/web-predict.png]

Run web/build.sh first (it builds the wasm and writes www/assets). Exits 0
when both pages report ok, 1 otherwise; prints each page's result as JSON.
Standard library only: the DevTools protocol goes over a pipe
(--remote-debugging-pipe: NUL-terminated JSON on file descriptors 3 and 4).
"""

import argparse
import base64
import fcntl
import functools
import http.server
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time

FLAGS = [
    "--headless=new",
    "--no-sandbox",
    "--enable-unsafe-webgpu",
    "--enable-features=Vulkan",
    "--use-angle=swiftshader",
    # This machine's network is closed: no background traffic.
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-quic",
    "--no-first-run",
    "--no-default-browser-check",
    "--remote-debugging-pipe",
    *os.environ.get("LATENTACT_CHROMIUM_FLAGS", "").split(),
]


class Quiet(http.server.SimpleHTTPRequestHandler):
    extensions_map = {
        **http.server.SimpleHTTPRequestHandler.extensions_map,
        ".wasm": "application/wasm",
        ".js": "text/javascript",
        ".safetensors": "application/octet-stream",
    }

    def log_message(self, *args):
        pass


class DevTools:
    """A minimal DevTools-protocol client over Chromium's debugging pipe."""

    def __init__(self, proc):
        self.proc = proc
        self.to_browser = os.fdopen(proc.to_browser_fd, "wb", buffering=0)
        self.from_browser = os.fdopen(proc.from_browser_fd, "rb", buffering=0)
        self.next_id = 0
        self.buffer = b""

    def _read_message(self):
        while b"\0" not in self.buffer:
            chunk = self.from_browser.read(1 << 16)
            if not chunk:
                raise RuntimeError("chromium closed the DevTools pipe")
            self.buffer += chunk
        msg, self.buffer = self.buffer.split(b"\0", 1)
        return json.loads(msg)

    def call(self, method, session=None, **params):
        self.next_id += 1
        msg = {"id": self.next_id, "method": method, "params": params}
        if session:
            msg["sessionId"] = session
        self.to_browser.write(json.dumps(msg).encode() + b"\0")
        while True:
            reply = self._read_message()
            if reply.get("id") == self.next_id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply.get("result", {})


def open_page(cdp, url):
    target = cdp.call("Target.createTarget", url="about:blank")["targetId"]
    session = cdp.call("Target.attachToTarget", targetId=target, flatten=True)["sessionId"]
    cdp.call("Page.enable", session=session)
    cdp.call("Runtime.enable", session=session)
    cdp.call("Emulation.setDeviceMetricsOverride", session=session,
             width=1200, height=680, deviceScaleFactor=1, mobile=False)
    cdp.call("Page.navigate", session=session, url=url)
    return session


def wait_result(cdp, session, timeout):
    """Polls window.latentactResult until the page sets it."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        r = cdp.call("Runtime.evaluate", session=session,
                     expression="JSON.stringify(window.latentactResult ?? null)",
                     returnByValue=True)
        value = r.get("result", {}).get("value")
        if value and value != "null":
            return json.loads(value)
        time.sleep(0.5)
    text = cdp.call("Runtime.evaluate", session=session,
                    expression="document.body ? document.body.innerText : ''",
                    returnByValue=True).get("result", {}).get("value", "")
    return {"ok": False, "error": f"no result after {timeout} s; the page says: {text[:2000]}"}


def launch(chromium, user_dir):
    # fds 3 and 4 of the child: it reads commands from 3 and writes replies to 4.
    cmd_r, cmd_w = os.pipe()
    rep_r, rep_w = os.pipe()

    def child_fds():
        # Via fds >= 10 first, so that placing one pipe end cannot clobber the other.
        a = fcntl.fcntl(cmd_r, fcntl.F_DUPFD, 10)
        b = fcntl.fcntl(rep_w, fcntl.F_DUPFD, 10)
        os.dup2(a, 3)
        os.dup2(b, 4)
        os.set_inheritable(3, True)
        os.set_inheritable(4, True)

    log = open(os.path.join(user_dir, "chromium.log"), "wb")
    proc = subprocess.Popen(
        [chromium, *FLAGS, f"--user-data-dir={user_dir}", "about:blank"],
        preexec_fn=child_fds, close_fds=False, stdout=subprocess.DEVNULL, stderr=log,
    )
    os.close(cmd_r)
    os.close(rep_w)
    proc.to_browser_fd, proc.from_browser_fd = cmd_w, rep_r
    return proc


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--www", default=os.path.join(here, "www"))
    ap.add_argument("--screenshot", default=None, help="where to save the predict page's PNG")
    ap.add_argument("--chromium", default=shutil.which("chromium") or "/usr/bin/chromium")
    ap.add_argument("--timeout", type=float, default=300, help="seconds per page")
    args = ap.parse_args()
    for need in ["pkg/latentact_web.js", "assets/kernels.json", "assets/native.safetensors"]:
        if not os.path.exists(os.path.join(args.www, need)):
            sys.exit(f"browser_test: {os.path.join(args.www, need)} is missing: run web/build.sh first")
    if not os.path.exists(args.chromium):
        sys.exit(f"browser_test: no chromium at {args.chromium} (apt-get install chromium)")

    server = http.server.ThreadingHTTPServer(
        ("127.0.0.1", 0), functools.partial(Quiet, directory=args.www))
    threading.Thread(target=server.serve_forever, daemon=True).start()
    base = f"http://127.0.0.1:{server.server_address[1]}"

    user_dir = tempfile.mkdtemp(prefix="latentact-chromium-")
    proc = launch(args.chromium, user_dir)
    ok = True
    try:
        cdp = DevTools(proc)
        for page in ["selfcheck.html", "index.html"]:
            t0 = time.time()
            session = open_page(cdp, f"{base}/{page}")
            result = wait_result(cdp, session, args.timeout)
            result["page"] = page
            result["seconds"] = round(time.time() - t0, 1)
            print(json.dumps(result))
            ok &= bool(result.get("ok"))
            if page == "index.html" and args.screenshot:
                shot = cdp.call("Page.captureScreenshot", session=session, format="png")
                os.makedirs(os.path.dirname(os.path.abspath(args.screenshot)), exist_ok=True)
                with open(args.screenshot, "wb") as f:
                    f.write(base64.b64decode(shot["data"]))
                print(f"browser_test: screenshot in {args.screenshot}", file=sys.stderr)
        cdp.call("Browser.close")
    except Exception as e:  # a broken pipe or protocol error fails the test, with chromium's log
        ok = False
        print(f"browser_test: {e}", file=sys.stderr)
        with open(os.path.join(user_dir, "chromium.log"), "rb") as f:
            sys.stderr.write(f.read()[-4000:].decode(errors="replace"))
    finally:
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
        server.shutdown()
        shutil.rmtree(user_dir, ignore_errors=True)
    print("browser_test: " + ("both pages ok" if ok else "FAILED"), file=sys.stderr)
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
