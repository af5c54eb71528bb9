#!/usr/bin/env python3
"""Screenshot of farsight's live page, once it has drawn some updates.

    python3 docs/images/live_page.py URL OUT.png [WIDTH HEIGHT]

URL is the page with its fragment, e.g.
`http://127.0.0.1:8080/#vehicle=synth&updates=3`: the page closes its stream after
`updates` updates and marks its body `data-done`, which this script waits for (at most
120 s) before it takes the picture. Plain `chromium --headless --screenshot` cannot wait
for that (the updates arrive by Server-Sent Events after the page has loaded), so this
drives headless Chromium over the DevTools protocol on a pipe, as
tests/tests/e2e_viewer.rs does: commands on Chromium's fd 3, answers on its fd 4, each
message NUL-terminated. Standard library only.
"""

import base64
import json
import os
import subprocess
import sys
import tempfile
import time


class Browser:
    """Headless Chromium with one page, driven over --remote-debugging-pipe."""

    def __init__(self, url, width, height):
        self.profile = tempfile.mkdtemp(prefix="farsight-chromium-")
        # The shell puts our pipes on fds 3 and 4, where Chromium expects them.
        self.child = subprocess.Popen(
            [
                "/bin/sh", "-c", 'exec "$0" "$@" 3<&0 4>&1 0</dev/null 1>/dev/null 2>/dev/null',
                "chromium", "--headless", "--no-sandbox", "--disable-gpu",
                "--disable-dev-shm-usage", "--no-first-run", "--hide-scrollbars",
                "--remote-debugging-pipe", f"--window-size={width},{height}",
                f"--user-data-dir={self.profile}", url,
            ],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE,
        )
        self.to_chrome = self.child.stdin.fileno()
        self.from_chrome = self.child.stdout.fileno()
        self.buffer = b""
        self.next_id = 0
        self.session = None
        targets = self.call("Target.getTargets", {})["targetInfos"]
        page = next(t for t in targets if t["type"] == "page")["targetId"]
        attached = self.call("Target.attachToTarget", {"targetId": page, "flatten": True})
        self.session = attached["sessionId"]

    def call(self, method, params):
        self.next_id += 1
        message = {"id": self.next_id, "method": method, "params": params}
        if self.session:
            message["sessionId"] = self.session
        os.write(self.to_chrome, json.dumps(message).encode() + b"\0")
        while True:
            while b"\0" not in self.buffer:
                chunk = os.read(self.from_chrome, 1 << 16)
                if not chunk:
                    sys.exit(f"chromium closed its pipe during {method}")
                self.buffer += chunk
            raw, self.buffer = self.buffer.split(b"\0", 1)
            answer = json.loads(raw)
            if answer.get("id") == self.next_id:
                if "error" in answer:
                    sys.exit(f"{method}: {answer['error']}")
                return answer["result"]

    def done(self):
        result = self.call("Runtime.evaluate", {
            "expression": "document.body && document.body.dataset.done === '1'",
            "returnByValue": True,
        })
        return result["result"].get("value") is True

    def close(self):
        self.child.kill()
        self.child.wait()
        subprocess.run(["rm", "-rf", self.profile], check=False)


def main():
    if len(sys.argv) not in (3, 5):
        sys.exit(__doc__)
    url, out = sys.argv[1], sys.argv[2]
    width, height = (int(sys.argv[3]), int(sys.argv[4])) if len(sys.argv) == 5 else (1280, 1000)
    browser = Browser(url, width, height)
    try:
        deadline = time.monotonic() + 120
        while not browser.done():
            if time.monotonic() > deadline:
                sys.exit("the page did not draw its updates within 120 s")
            time.sleep(0.2)
        shot = browser.call("Page.captureScreenshot", {"format": "png"})
        with open(out, "wb") as f:
            f.write(base64.b64decode(shot["data"]))
    finally:
        browser.close()


if __name__ == "__main__":
    main()
