"""How fast ``gridnav view`` paints, and how little of a remote file it reads.

    python tools/bench_view.py [FILE.h5] [--screenshot results/view/screenshot.png]
    # default FILE: data/kitchen.h5 (gridnav data renders it)

Serves FILE with ``gridnav view``'s server on the loopback interface and opens the page in a
headless Chromium (Debian's chromium and chromedriver, driven by Selenium): the time from
navigation to the drawn map (``window.gridnavFirstPaint``, the page's own mark), three times.
Then serves the same file over HTTP from a static server (range requests, as any would) and
opens it with ``gridnav view`` as a URL: the bytes read to open it, to paint the page (map
and card) and after a click on a state (its views), each against the file's size, as
``tools/bench_http.py`` measures the other readers. ``--screenshot``: a picture of the page
with a state selected and a shortest path drawn to a target.
"""

import argparse
import shutil
import statistics
import sys
import tempfile
import threading
from contextlib import contextmanager
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from http_server import serving  # noqa: E402  (the tests' loopback server)


@contextmanager
def served(viewer):
    from gridnav.view import make_server

    server = make_server(viewer, "127.0.0.1", 0)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}"
    finally:
        server.shutdown()
        server.server_close()


def browser():
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    chromium, driver = shutil.which("chromium"), shutil.which("chromedriver")
    if not (chromium and driver):
        sys.exit("needs Debian's chromium and chromium-driver (apt-get install chromium chromium-driver)")
    options = webdriver.ChromeOptions()
    options.binary_location = chromium
    for flag in ("--headless=new", "--no-sandbox", "--disable-gpu", "--window-size=1400,860"):
        options.add_argument(flag)
    return webdriver.Chrome(service=Service(driver), options=options)


def first_paint(driver, url) -> float:
    from selenium.webdriver.support.ui import WebDriverWait

    driver.get(url)
    WebDriverWait(driver, 30).until(lambda d: d.execute_script("return window.gridnavFirstPaint !== undefined"))
    return float(driver.execute_script("return window.gridnavFirstPaint"))


def click_state(driver, state):
    from selenium.webdriver.common.by import By

    driver.execute_script("arguments[0].dispatchEvent(new MouseEvent('click', {bubbles: true}))",
                          driver.find_element(By.CSS_SELECTOR, f'#states polygon[data-state="{state}"]'))


def wait_views(driver, count):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    WebDriverWait(driver, 30).until(lambda d: len(d.find_elements(By.CSS_SELECTOR, "#views img")) == count and all(
        d.execute_script("return arguments[0].complete && arguments[0].naturalWidth > 0", img)
        for img in d.find_elements(By.CSS_SELECTOR, "#views img")))


def main():
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    from gridnav.data.dataset import GridFile
    from gridnav.view import Viewer

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("file", nargs="?", type=Path, default=ROOT / "data" / "kitchen.h5")
    parser.add_argument("--screenshot", type=Path)
    args = parser.parse_args()
    if not args.file.is_file():
        sys.exit(f"{args.file}: no such file (run `gridnav data` first, or name a grid file)")
    size = args.file.stat().st_size
    with GridFile(args.file) as grid:
        state, valid = grid.num_states // 2, int(grid.valid()[grid.num_states // 2].sum())
        target = int(grid.distances()[state].argmax())
    driver = browser()
    try:
        viewer = Viewer([args.file])
        with served(viewer) as base:
            times = [first_paint(driver, base + "/") for _ in range(3)]
            print(f"{args.file} ({size / 2**20:.1f} MiB, {viewer.datasets[0].grid.num_states} states), local: "
                  f"first paint {statistics.median(times):.0f} ms (median of 3: "
                  f"{', '.join(f'{t:.0f}' for t in times)} ms)")
            if args.screenshot:
                click_state(driver, target)
                wait_views(driver, int(viewer.datasets[0].valid[target].sum()))
                driver.find_element(By.ID, "set-target").click()
                click_state(driver, state)
                wait_views(driver, valid)
                WebDriverWait(driver, 30).until(lambda d: d.find_elements(By.ID, "path-line"))
                args.screenshot.parent.mkdir(parents=True, exist_ok=True)
                driver.save_screenshot(str(args.screenshot))
                print(f"wrote {args.screenshot} (state {state} selected, the shortest path to target {target})")
        viewer.close()
        with tempfile.TemporaryDirectory() as folder, serving(folder) as site:
            shutil.copy(args.file, Path(folder) / args.file.name)
            viewer = Viewer([f"{site.url}/{args.file.name}"])
            remote = viewer.datasets[0].grid
            rows = [("open the file", remote.transferred_bytes)]
            with served(viewer) as base:
                paint = first_paint(driver, base + "/")
                WebDriverWait(driver, 30).until(lambda d: d.find_element(By.ID, "card").text)
                rows.append(("first paint: map and card", remote.transferred_bytes))
                click_state(driver, state)
                wait_views(driver, valid)
                rows.append((f"a click on state {state}: its {valid} views and 4 headings", remote.transferred_bytes))
            viewer.close()
        print(f"over HTTP (a static server on the loopback interface): first paint {paint:.0f} ms")
        print(f"{'':<46} {'bytes read':>12} {'of the file':>12}")
        for what, read in rows:
            print(f"{what:<46} {read:>12,} {100 * read / size:>11.2f}%")
    finally:
        driver.quit()


if __name__ == "__main__":
    main()
