#!/usr/bin/env python3
"""The click-labeler in a real browser: headless Chromium clicks a tree on the served page.

`salon label --serve` drives the simulator for a few seconds and serves its frames. This
script drives Debian's Chromium through its ChromeDriver with selenium (pip install selenium;
pointed at the system's driver, so nothing is downloaded), picks a frame whose simulator ground
truth shows a tree, clicks the middle of the tree on the page as a person would, and checks:

* the labels file holds one label `tree`, cost 1.0, made at exactly the clicked pixel;
* the page reports it, and the engine's cost at the clicked pixel is now near lethal;
* the overlay the page shows was redrawn after the label.

It saves a screenshot of the page (`--screenshot`, for docs/pictures/labeler.png).

    python3 tools/browser/label_click.py --salon target/release/salon --screenshot shot.png

Needs `chromium` and `chromedriver` (Debian: apt-get install chromium chromium-driver) and
selenium. Without them it says so and exits 77 (skipped), except in CI (`CI=true`), where that is
a failure.
"""

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import tomllib
import urllib.error
import urllib.request

CHROME_ARGS = [
    "--headless=new",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--window-size=1100,1100",
]


def fail(message):
    print(f"label_click: FAILED: {message}", file=sys.stderr)
    sys.exit(1)


def http(method, url, timeout=60):
    request = urllib.request.Request(url, method=method)
    try:
        with urllib.request.urlopen(request, timeout=timeout) as r:
            return json.loads(r.read() or b"null")
    except urllib.error.HTTPError as e:
        raise RuntimeError(f"{method} {url}: {e.code} {e.read()[:400]!r}") from None


class Browser:
    """Headless Chromium under selenium, with the few calls this test needs."""

    def __init__(self, profile_dir):
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service

        options = webdriver.ChromeOptions()
        options.binary_location = shutil.which("chromium")
        for arg in CHROME_ARGS + [f"--user-data-dir={profile_dir}"]:
            options.add_argument(arg)
        # The system's driver, named, so that selenium's manager looks nothing up online.
        self.driver = webdriver.Chrome(service=Service(executable_path=shutil.which("chromedriver")), options=options)

    def go(self, url):
        self.driver.get(url)

    def script(self, source):
        return self.driver.execute_script(source)

    def until(self, source, what, timeout_s=30):
        from selenium.common.exceptions import TimeoutException
        from selenium.webdriver.support.ui import WebDriverWait

        try:
            return WebDriverWait(self.driver, timeout_s, poll_frequency=0.1).until(lambda d: d.execute_script(source))
        except TimeoutException:
            fail(f"timed out waiting for {what}")

    def click_at(self, x, y):
        """A real mouse click at viewport coordinates (x, y)."""
        from selenium.webdriver.common.actions.action_builder import ActionBuilder

        actions = ActionBuilder(self.driver)
        actions.pointer_action.move_to_location(x, y).click()
        actions.perform()

    def screenshot(self, path):
        self.driver.save_screenshot(path)

    def quit(self):
        try:
            self.driver.quit()
        except Exception:  # the browser may be gone already
            pass


def start_server(salon, work):
    """`salon label --serve` on a free port; its address once it is listening."""
    server = subprocess.Popen(
        [salon, "label", "--serve", "--port", "0", "--seconds", "12", "--every", "3",
         "--out", os.path.join(work, "labels.toml"), "--site", os.path.join(work, "site")],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    line = server.stdout.readline()
    if "http://" not in line:
        server.kill()
        fail(f"salon label --serve printed no address: {line!r}")
    return server, "http://" + line.split("http://")[1].split("/")[0]


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--salon", default="target/release/salon")
    parser.add_argument("--screenshot", help="where the page's screenshot goes (PNG)")
    args = parser.parse_args()
    try:
        import selenium  # noqa: F401
    except ImportError:
        selenium = None
    if not (shutil.which("chromium") and shutil.which("chromedriver") and selenium):
        message = ("chromium, chromedriver and selenium are needed "
                   "(apt-get install chromium chromium-driver; pip install selenium)")
        if os.environ.get("CI") == "true":
            fail(message)
        print(f"label_click: skipped: {message}")
        sys.exit(77)

    work = tempfile.mkdtemp(prefix="salon-label-click-")
    server, address = start_server(args.salon, work)
    browser = None
    try:
        browser = Browser(os.path.join(work, "chromium-profile"))

        state = http("GET", f"{address}/api/state")
        tree_frames = [(i, f) for i, f in enumerate(state["frames"]) if "tree" in f["truth"]]
        if not tree_frames:
            fail("no served frame shows a tree")
        index, frame = tree_frames[0]
        px, py = frame["truth"]["tree"]

        browser.go(address + "/")
        browser.until("return document.querySelectorAll('#frame-select option').length > 0", "the frame list")
        browser.script(
            "const s = document.getElementById('frame-select');"
            f"s.value = '{index}'; s.dispatchEvent(new Event('change'));")
        shown = f"/overlays/{frame['name']}.png?v=0"
        browser.until(f"const i = document.getElementById('view'); return i.complete && i.naturalWidth > 0 "
                      f"&& (document.body.dataset.shown || '').endsWith('{shown}');", "the frame's overlay")
        # Where the tree's pixel is on the screen, at whatever size the page shows the frame.
        x, y = browser.script(
            "const i = document.getElementById('view'); const r = i.getBoundingClientRect();"
            "const sx = i.clientWidth / i.naturalWidth, sy = i.clientHeight / i.naturalHeight;"
            f"return [r.left + i.clientLeft + ({px} + 0.5) * sx, r.top + i.clientTop + ({py} + 0.5) * sy];")
        browser.click_at(round(x), round(y))
        status = browser.until(
            "const t = document.getElementById('status').textContent;"
            "return (t.includes('saved') || t.includes('not labelled')) ? t : null;", "the label's answer")
        if "saved" not in status:
            fail(f"the page says: {status}")

        with open(os.path.join(work, "labels.toml"), "rb") as f:
            labels = tomllib.load(f)["labels"]
        if len(labels) != 1:
            fail(f"{len(labels)} labels in the file, not 1")
        label = labels[0]
        if label["name"] != "tree" or label["cost"] != 1.0:
            fail(f"the label is {label['name']!r} at cost {label['cost']}, not 'tree' at 1.0")
        if not label["source"].endswith(f"pixel {px},{py}"):
            fail(f"the label was made at {label['source']!r}, not at the tree's pixel {px},{py}")
        cost = http("GET", f"{address}/api/cost?frame={frame['name']}&x={px}&y={py}")["cost"]
        if not cost > 0.8:
            fail(f"the clicked tree costs {cost} after the label, not near lethal")
        browser.until(f"return (document.body.dataset.shown || '').endsWith('/overlays/{frame['name']}.png?v=1')"
                      " && document.getElementById('view').complete", "the redrawn overlay")
        listed = browser.script("return document.getElementById('labels').textContent")
        if "tree" not in listed:
            fail(f"the page's label list does not show the tree: {listed!r}")
        if args.screenshot:
            browser.screenshot(args.screenshot)
        print(f"label_click: ok: clicked the tree at pixel {px},{py} of frame {frame['name']} in Chromium; "
              f"labels file has it; its cost is now {cost:.2f}"
              + (f"; screenshot {args.screenshot}" if args.screenshot else ""))
    finally:
        if browser:
            browser.quit()
        server.kill()
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
