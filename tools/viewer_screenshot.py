"""A picture of a recording in rerun's web viewer, taken by headless Chromium.

    rerun RUN/stream.rrd --serve-web --bind 127.0.0.1 --web-viewer-port 9091 --port 9878 &
    python tools/viewer_screenshot.py \\
        "http://127.0.0.1:9091/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A9878%2Fproxy" \\
        docs/viewer.png --wait 120

Needs Debian's ``chromium`` (WebGL on SwiftShader, no display) and ``websocket-client``
(``pip install websocket-client``; not a dependency of the package). Chromium's own
``--screenshot`` fires before the viewer's WebAssembly has started, so this drives it over
the DevTools protocol and captures after ``--wait`` seconds of real time. The software
renderer streams a recording slowly: a short one (a minute of frames) shows its layout
within two minutes.
"""

from __future__ import annotations

import argparse
import base64
import json
import subprocess
import time
import urllib.request
from pathlib import Path

from tqdm import tqdm

DEVTOOLS_PORT = 9222


def _devtools_page() -> str:
    """The websocket address of the browser's first page, once it answers."""
    for _ in range(100):
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{DEVTOOLS_PORT}/json") as reply:
                tabs = json.load(reply)
            return next(t["webSocketDebuggerUrl"] for t in tabs if t["type"] == "page")
        except (OSError, StopIteration):
            time.sleep(0.2)
    raise SystemExit("error: Chromium's DevTools did not answer")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("url", help="the web viewer's address with the recording's ?url=")
    parser.add_argument("out", type=Path, help="PNG to write")
    parser.add_argument("--wait", type=float, default=120.0, help="seconds before the picture")
    parser.add_argument("--size", type=int, nargs=2, default=(1600, 1000), help="width height")
    args = parser.parse_args()
    import websocket  # websocket-client

    width, height = args.size
    browser = subprocess.Popen(
        ["chromium", "--headless=new", "--no-sandbox", "--disable-dev-shm-usage",
         "--use-gl=angle", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
         f"--window-size={width},{height}", f"--remote-debugging-port={DEVTOOLS_PORT}",
         "--remote-allow-origins=*", "about:blank"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    try:
        ws = websocket.create_connection(_devtools_page(), timeout=args.wait + 60)
        calls = 0

        def call(method: str, **params) -> dict:
            nonlocal calls
            calls += 1
            ws.send(json.dumps({"id": calls, "method": method, "params": params}))
            while True:
                reply = json.loads(ws.recv())
                if reply.get("id") == calls:
                    return reply

        call("Emulation.setDeviceMetricsOverride", width=width, height=height,
             deviceScaleFactor=1, mobile=False)
        call("Page.navigate", url=args.url)
        for _ in tqdm(range(int(args.wait)), desc="viewer loading", unit="s"):
            time.sleep(1)
        shot = call("Page.captureScreenshot", format="png")["result"]["data"]
        args.out.write_bytes(base64.b64decode(shot))
        print(json.dumps({"out": str(args.out), "waited_s": args.wait, "size": [width, height]}))
    finally:
        browser.terminate()


if __name__ == "__main__":
    main()
