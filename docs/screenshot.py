"""Screenshot of an .rrd in Rerun's web viewer (served on 127.0.0.1) with headless Chromium.

Usage: python docs/screenshot.py REPORT.rrd OUT.png  (needs Debian's chromium and `pip install playwright`).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from playwright.sync_api import sync_playwright

ARGS = [
    "--no-sandbox",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--enable-unsafe-swiftshader",
    "--use-angle=swiftshader",
    "--ignore-gpu-blocklist",
]


def main(rrd: str, out: str, wait_s: float = 40.0) -> None:
    rerun = str(Path(sys.executable).with_name("rerun"))
    server = subprocess.Popen(
        [rerun, "--web-viewer", "--bind", "127.0.0.1", "--web-viewer-port", "9193", "--port", "9879", rrd],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,  # close() stops the wrapper and the viewer binary it starts
    )
    try:
        time.sleep(3)
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path="/usr/bin/chromium", headless=True, args=ARGS)
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            page.goto("http://127.0.0.1:9193/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A9879%2Fproxy")
            time.sleep(wait_s)  # the viewer compiles its shaders on the software rasteriser
            page.screenshot(path=out)
            browser.close()
    finally:
        os.killpg(server.pid, signal.SIGTERM)  # the wrapper and the viewer binary it started


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
