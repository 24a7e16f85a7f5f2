"""gridnav view: the API (in process and over a socket, local and remote files) and the page in
a real headless browser (Debian's chromium with chromedriver, driven by Selenium)."""

import json
import shutil
import urllib.error
import urllib.request
import warnings

import cv2
import numpy as np
import pytest
from browser import chromium, click_state, wait_views
from conftest import make_grid
from http_server import serving

from gridnav.data.card import Card
from gridnav.data.dataset import GridFile, write_grid
from gridnav.data.layout import Labels, Occupancy
from gridnav.view import Viewer, distances_to, running

LABELS = Labels(["background", "wall_0", "chair_0"], [0, 1, 2], ["background", "wall", "chair"])


@pytest.fixture
def rich_file(tmp_path):
    """A grid with depth, label maps, an occupancy raster and a dataset card."""
    grid = make_grid(np.ones((4, 5), bool), views=3, size=16, depth=True, name="room")
    n, k, h, w = grid.rgb.shape[:4]
    instance = np.zeros((n, k, h, w), np.uint16)
    instance[:, :, h // 2:] = 1
    instance[:, :, h // 2:, : w // 3] = 2
    grid.instance, grid.classes, grid.labels = instance, LABELS.instance_class[instance], LABELS
    raster = np.full((40, 50), 255, np.uint8)
    raster[:4] = 0
    grid.occupancy = Occupancy(raster, (0.5, -2.5), 0.05)
    grid.card = Card(title="A test room", license="CC-BY-4.0", authors=("A. Author",))
    path = tmp_path / "room.h5"
    write_grid(path, grid)
    return path


def get(viewer, target):
    status, kind, body = viewer.answer(target)
    return int(status), kind, (json.loads(body) if kind == "application/json" else body)


def test_the_api_answers_from_the_file_and_refuses_what_is_not_there(rich_file):
    viewer = Viewer([rich_file])
    try:
        with GridFile(rich_file) as grid:
            facts = get(viewer, "/api/files")[2]["files"][0]
            assert facts["states"] == grid.num_states and facts["layers"] == ["rgb", "depth", "instance", "class"]
            assert facts["occupancy"] and facts["remote"] is False and facts["transferred_bytes"] is None
            status, _, the_map = get(viewer, "/api/files/0/map")
            assert status == 200 and len(the_map["states"]) == grid.num_states
            assert len(the_map["cells"]) == 20 and the_map["occupancy"]["rows"] == 40
            # a state: its views' validity and poses, its cell's four headings
            s = 4
            state = get(viewer, f"/api/files/0/states/{s}")[2]
            assert state["valid"] == grid.valid()[s].tolist()
            assert sorted(state["headings"]) == sorted(np.flatnonzero((grid.cell == grid.cell[s]).all(1)).tolist())
            # a view as PNG: the file's pixels
            status, kind, png = get(viewer, f"/api/files/0/states/{s}/views/0.png")
            assert (status, kind) == (200, "image/png")
            decoded = cv2.cvtColor(cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
            assert np.array_equal(decoded, grid.rgb[s, 0])
            for layer in ("depth", "instance", "class"):
                assert get(viewer, f"/api/files/0/states/{s}/views/1.png?layer={layer}")[:2] == (200, "image/png")
            assert get(viewer, "/api/files/0/occupancy.png")[:2] == (200, "image/png")
            # a path: as long as graph/shortest_path says, each step a move of the graph
            distances = grid.distances()
            for start, goal in ((0, grid.num_states - 1), (7, 30), (12, 12)):
                path = get(viewer, f"/api/files/0/path?start={start}&target={goal}")[2]
                assert path["distance"] == path["file_distance"] == distances[start, goal]
                assert len(path["states"]) == distances[start, goal] + 1 and path["states"][-1] == goal
                assert all(b in grid.next_state[a] for a, b in zip(path["states"], path["states"][1:]))
                assert path["distances"] == distances[:, goal].tolist()
            card = get(viewer, "/api/files/0/card")[2]
            checksums = card["checksums"]
            assert card["card"]["title"] == "A test room" and checksums["recorded"] == checksums["datasets"]
            assert card["validation"] is None
            assert get(viewer, "/api/files/0/validate")[2] == {"valid": True, "problems": [], "unverified": []}
        # refused, with a message and never a traceback
        refused = {"/api/files/1/map": (404, "no file '1'"), "/api/files/x/map": (404, "no file 'x'"),
                   "/api/files/0/states/9999": (404, "no state '9999'"), "/api/files/0/states/-1": (404, "no state"),
                   "/api/files/0/states/0/views/7.png": (404, "no view '7'"),
                   "/api/files/0/states/0/views/0.png?layer=normals": (400, "layer 'normals'"),
                   "/api/files/0/path?start=0": (400, "give ?target="), "/api/files/0/policy?target=0": (404, "--run"),
                   "/../../etc/passwd": (404, "no such page"), "/view.js/../../pyproject.toml": (404, "no such page"),
                   "/api/files/0/../../../etc/passwd": (404, "no such API call")}
        for target, (status, message) in refused.items():
            got, kind, body = get(viewer, target)
            assert (got, kind) == (status, "application/json") and message in body["error"], target
        invalid_view = int(np.flatnonzero(~GridFile(rich_file).valid()[:, 2])[0])
        assert get(viewer, f"/api/files/0/states/{invalid_view}/views/2.png")[0] == 404
    finally:
        viewer.close()


def test_distances_to_a_target_by_breadth_first_search_match_the_stored_table(rich_file):
    with GridFile(rich_file) as grid:
        table = grid.distances()
        for goal in (0, 17, grid.num_states - 1):
            assert distances_to(grid.next_state.astype(np.int64), goal).tolist() == table[:, goal].tolist()


def test_over_a_socket_and_over_http_a_remote_file_opens_after_a_small_share_of_it(tmp_path, rich_file):
    with serving(tmp_path / "site") as site:
        (tmp_path / "site").mkdir(exist_ok=True)
        shutil.copy(rich_file, tmp_path / "site" / "room.h5")
        url = f"{site.url}/room.h5"
        viewer = Viewer([rich_file, url])
        try:
            with running(viewer) as base:
                files = json.load(urllib.request.urlopen(f"{base}/api/files"))["files"]
                remote = files[1]
                assert remote["remote"] and remote["states"] == files[0]["states"]
                share = remote["transferred_bytes"] / remote["size_bytes"]
                png = urllib.request.urlopen(f"{base}/api/files/1/states/3/views/0.png").read()
                assert png == urllib.request.urlopen(f"{base}/api/files/0/states/3/views/0.png").read()
                after = json.load(urllib.request.urlopen(f"{base}/api/files"))["files"][1]["transferred_bytes"]
                assert after > remote["transferred_bytes"]  # the view was read on demand
                page = urllib.request.urlopen(f"{base}/").read().decode()
                assert "<svg id=\"map\"" in page and urllib.request.urlopen(f"{base}/view.js").status == 200
                with pytest.raises(urllib.error.HTTPError) as refused:
                    urllib.request.urlopen(f"{base}/api/files/1/states/99999")
                assert refused.value.code == 404 and "no state" in json.load(refused.value)["error"]
        finally:
            viewer.close()
    assert share < 0.6  # this tiny file is mostly metadata; tools/bench_view.py measures a real one


def test_the_command_refuses_a_bad_file_and_a_taken_port(tmp_path, rich_file):
    from click.testing import CliRunner

    from gridnav.cli import main

    bad = tmp_path / "bad.h5"
    bad.write_bytes(b"not hdf5")
    result = CliRunner().invoke(main, ["view", str(bad)])
    assert result.exit_code != 0 and "bad.h5" in result.output and "Traceback" not in result.output
    viewer = Viewer([rich_file])
    try:
        with running(viewer) as base:
            port = base.rsplit(":", 1)[1]
            result = CliRunner().invoke(main, ["view", str(rich_file), "--port", port])
            assert result.exit_code == 1 and f"cannot serve on 127.0.0.1:{port}" in result.output
            assert "--port" in result.output
    finally:
        viewer.close()


def _browser():
    """A headless Chromium, or None (with a printed warning) where it cannot run."""
    driver, reason = chromium()
    if driver is None:
        message = f"gridnav view's browser test skipped: {reason}"
        print(message)
        warnings.warn(message, stacklevel=2)
    return driver


@pytest.mark.slow
def test_the_page_in_a_real_browser_shows_views_paths_and_the_card(tmp_path, rich_file):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    browser = _browser()
    if browser is None:
        pytest.skip("no headless browser here (see the printed warning)")
    viewer = Viewer([rich_file])
    try:
        with running(viewer) as base, GridFile(rich_file) as grid:
            browser.get(base + "/")
            wait = WebDriverWait(browser, 20)
            wait.until(lambda b: b.execute_script("return window.gridnavFirstPaint !== undefined"))
            markers = browser.find_elements(By.CSS_SELECTOR, "#states polygon.state")
            assert len(markers) == grid.num_states
            wait.until(lambda b: "A test room" in b.find_element(By.ID, "card").text)
            assert "CC-BY-4.0" in browser.find_element(By.ID, "card").text
            # a click on a state shows its views, loaded
            start, goal = 2, grid.num_states - 3

            click_state(browser, goal)
            wait.until(lambda b: b.find_element(By.ID, "state-id").text == str(goal))
            wait_views(browser, int(grid.valid()[goal].sum()))
            assert len(browser.find_elements(By.CSS_SELECTOR, "#headings img")) == 4
            # the target, then a path from another state whose length is graph/shortest_path's
            browser.find_element(By.ID, "set-target").click()
            wait.until(lambda b: b.find_element(By.ID, "target-id").text == str(goal))
            click_state(browser, start)
            distance = int(grid.distances()[start, goal])
            wait.until(lambda b: b.find_element(By.ID, "path-length").text == str(distance))
            assert browser.find_element(By.ID, "file-distance").text == str(distance)
            drawn = browser.find_element(By.ID, "path-line").get_attribute("data-states").split(",")
            assert len(drawn) == distance + 1 and drawn[0] == str(start) and drawn[-1] == str(goal)
            # a depth layer, then validate's verdict
            browser.execute_script("const l = document.getElementById('layer'); l.value = 'depth';"
                                   "l.dispatchEvent(new Event('change'))")
            over = "#views img.over"
            wait.until(lambda b: "layer=depth" in b.find_element(By.CSS_SELECTOR, over).get_attribute("src"))
            assert "layer=rgb" in browser.find_element(By.CSS_SELECTOR, "#views img.under").get_attribute("src")
            browser.find_element(By.ID, "overlay").click()  # the layer alone
            wait.until(lambda b: not b.find_elements(By.CSS_SELECTOR, "#views img.under"))
            browser.find_element(By.ID, "validate").click()
            wait.until(lambda b: b.find_element(By.ID, "verdict").text.startswith("valid"))
            assert browser.find_element(By.ID, "error").get_attribute("hidden") is not None  # no error shown
            assert browser.get_screenshot_as_png()[:4] == b"\x89PNG"
    finally:
        browser.quit()
        viewer.close()


def test_with_a_run_the_api_gives_the_policys_moves_and_its_greedy_episode(tmp_path, rich_file):
    from merlin.config import TrainConfig
    from merlin.trainer import train

    run = tmp_path / "run"
    train(TrainConfig(data=[str(rich_file)], steps=200, workers=1, envs_per_worker=4, image_size=40, feature_dim=16,
                      hidden=16, max_steps=20, algo="a2c", log_every=100, pretrain_samples=0), run, progress=False,
          echo=lambda *_: None)
    viewer = Viewer([rich_file], run=run)
    try:
        status, _, policy = get(viewer, "/api/files/0/policy?target=5&start=30")
        assert status == 200 and policy["target"] == 5 and policy["env_index"] == 0
        assert len(policy["arrows"]) == 20  # one per cell, in metres: at most one step long
        assert all(np.hypot(dx, dy) <= 0.5 + 1e-6 for _, _, dx, dy in policy["arrows"])
        episode = policy["episode"]
        assert episode[0] == 30 and len(episode) <= 21 and policy["reached"] == (episode[-1] == 5)
        assert get(viewer, "/api/files/0/policy?target=5")[2]["episode"] == []  # no start: arrows only
    finally:
        viewer.close()
