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
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from browser import chromium, click_state, wait_views  # noqa: E402  (the tests' headless Chromium)
from http_server import serving  # noqa: E402  (the tests' loopback server)


def first_paint(driver, url) -> float:
    """Milliseconds from navigation to the drawn map (the page's own mark)."""
    from selenium.webdriver.support.ui import WebDriverWait

    driver.get(url)
    WebDriverWait(driver, 30).until(lambda d: d.execute_script("return window.gridnavFirstPaint !== undefined"))
    return float(driver.execute_script("return window.gridnavFirstPaint"))



def main():
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    from gridnav.data.dataset import GridFile
    from gridnav.view import Viewer
    from gridnav.view import running as served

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
    driver, reason = chromium()
    if driver is None:
        sys.exit(f"needs a headless browser: {reason}")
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
