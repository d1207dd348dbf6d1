#!/usr/bin/env python3
"""Drives headless Chromium over the DevTools protocol on a pipe
(--remote-debugging-pipe: fd 3 in, fd 4 out, NUL-terminated JSON), with
nothing but the standard library.

One shot: opens URL, waits until the JavaScript expression --until is true
(polling; the page updates itself from its live stream), prints the JSON
value of --read and, with --screenshot, saves a PNG of the whole page.
Exit status 1, with what the page showed, when --until is not true within
--timeout.

--serve: one browser for a test's several steps. Reads one JSON command a
line on stdin and answers one JSON line on stdout:
  {"open": URL}                       -> {"ok": true}
  {"until": EXPR, "timeout": SECONDS} -> {"ok": true} or {"ok": false, "shown": PAGE TEXT}
  {"read": EXPR}                      -> {"value": JSON VALUE}
  {"screenshot": PATH}                -> {"ok": true}
and {"error": WHY} when a command fails.
"""
import argparse
import base64
import fcntl
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time


class Browser:
    def __init__(self, exe, width, height):
        self.profile = tempfile.mkdtemp(prefix="grip-chromium-")
        to_chrome_r, self.to_chrome = os.pipe()
        self.from_chrome, from_chrome_w = os.pipe()
        # Above fds 3 and 4, so that putting one there cannot close the other.
        hi_in, hi_out = (fcntl.fcntl(fd, fcntl.F_DUPFD, 10) for fd in (to_chrome_r, from_chrome_w))
        os.close(to_chrome_r)
        os.close(from_chrome_w)

        def wire():
            os.dup2(hi_in, 3)
            os.dup2(hi_out, 4)

        self.proc = subprocess.Popen(
            [
                exe,
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--disable-dev-shm-usage",
                "--no-first-run",
                "--no-default-browser-check",
                "--hide-scrollbars",
                f"--user-data-dir={self.profile}",
                f"--window-size={width},{height}",
                "--remote-debugging-pipe",
                "about:blank",
            ],
            pass_fds=(3, 4),
            preexec_fn=wire,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        os.close(hi_in)
        os.close(hi_out)
        self.next_id = 0
        self.buffer = b""
        self.session = None

    def send(self, method, params=None, session=True):
        self.next_id += 1
        msg = {"id": self.next_id, "method": method, "params": params or {}}
        if session and self.session:
            msg["sessionId"] = self.session
        os.write(self.to_chrome, json.dumps(msg).encode() + b"\0")
        while True:
            reply = self.receive()
            if reply.get("id") == self.next_id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply["result"]

    def receive(self):
        while b"\0" not in self.buffer:
            chunk = os.read(self.from_chrome, 1 << 16)
            if not chunk:
                raise RuntimeError("chromium closed the DevTools pipe")
            self.buffer += chunk
        message, self.buffer = self.buffer.split(b"\0", 1)
        return json.loads(message)

    def open(self, url):
        target = self.send("Target.createTarget", {"url": "about:blank"}, session=False)["targetId"]
        attached = self.send("Target.attachToTarget", {"targetId": target, "flatten": True}, session=False)
        self.session = attached["sessionId"]
        self.send("Page.enable")
        self.send("Page.navigate", {"url": url})

    def evaluate(self, expression):
        result = self.send("Runtime.evaluate", {"expression": expression, "returnByValue": True, "awaitPromise": True})
        if "exceptionDetails" in result:
            raise RuntimeError(f"{expression}: {result['exceptionDetails'].get('text')}")
        return result["result"].get("value")

    def wait_until(self, expression, timeout):
        """Whether `expression` became true within `timeout` seconds; one
        that throws (the page is still loading) is not true yet."""
        deadline = time.monotonic() + timeout
        guarded = f"(() => {{ try {{ return Boolean({expression}); }} catch (e) {{ return false; }} }})()"
        while not self.evaluate(guarded):
            if time.monotonic() > deadline:
                return False
            time.sleep(0.2)
        return True

    def shown(self):
        return self.evaluate("document.body ? document.body.innerText : ''")

    def screenshot(self, path):
        """The whole page, not only the window."""
        size = self.send("Page.getLayoutMetrics")["cssContentSize"]
        clip = {"x": 0, "y": 0, "width": size["width"], "height": size["height"], "scale": 1}
        png = self.send("Page.captureScreenshot", {"format": "png", "captureBeyondViewport": True, "clip": clip})["data"]
        with open(path, "wb") as f:
            f.write(base64.b64decode(png))

    def close(self):
        try:
            self.send("Browser.close", session=False)
        except (RuntimeError, OSError):
            pass
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        shutil.rmtree(self.profile, ignore_errors=True)


def serve(browser):
    for line in sys.stdin:
        if not line.strip():
            continue
        try:
            command = json.loads(line)
            if "open" in command:
                if browser.session is None:
                    browser.open(command["open"])
                else:
                    browser.send("Page.navigate", {"url": command["open"]})
                answer = {"ok": True}
            elif "until" in command:
                ok = browser.wait_until(command["until"], float(command.get("timeout", 60)))
                answer = {"ok": True} if ok else {"ok": False, "shown": browser.shown()}
            elif "read" in command:
                answer = {"value": browser.evaluate(command["read"])}
            elif "screenshot" in command:
                browser.screenshot(command["screenshot"])
                answer = {"ok": True}
            else:
                answer = {"error": f"unknown command {command}"}
        except (RuntimeError, OSError, ValueError, KeyError) as e:
            answer = {"error": str(e)}
        print(json.dumps(answer), flush=True)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("url", nargs="?")
    p.add_argument("--serve", action="store_true", help="take commands on stdin (see above)")
    p.add_argument("--until", help="JavaScript expression to wait for")
    p.add_argument("--read", help="JavaScript expression whose JSON value is printed")
    p.add_argument("--screenshot", help="PNG to write once --until holds")
    p.add_argument("--timeout", type=float, default=60.0, help="seconds to wait for --until")
    p.add_argument("--size", default="1400x900", help="window size WIDTHxHEIGHT")
    p.add_argument("--chromium", default=os.environ.get("CHROMIUM", "chromium"))
    a = p.parse_args()
    if not a.serve and not (a.url and a.until and a.read):
        p.error("give URL, --until and --read, or --serve")
    exe = shutil.which(a.chromium)
    if exe is None:
        sys.exit(f"{a.chromium} not found (Debian: apt-get install chromium)")
    width, height = (int(v) for v in a.size.split("x"))
    browser = Browser(exe, width, height)
    try:
        if a.serve:
            serve(browser)
            return
        browser.open(a.url)
        if not browser.wait_until(a.until, a.timeout):
            sys.exit(f"{a.until} was not true within {a.timeout} s; the page showed:\n{browser.shown()}")
        value = browser.evaluate(a.read)
        if a.screenshot:
            browser.screenshot(a.screenshot)
        print(json.dumps(value))
    finally:
        browser.close()


if __name__ == "__main__":
    main()
