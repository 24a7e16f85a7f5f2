"""A headless Chromium for the viewer's tests and ``tools/bench_view.py``: Debian's chromium and
chromedriver driven by Selenium, and the two page actions both use."""

import shutil


def chromium():
    """(driver, None), or (None, why not) where Selenium, chromium or chromedriver is missing."""
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
    except ImportError:
        return None, "selenium is not installed (pip install selenium)"
    binary, driver = shutil.which("chromium"), shutil.which("chromedriver")
    if not (binary and driver):
        return None, "Debian's chromium and chromium-driver are not installed (.ci/run installs them)"
    options = webdriver.ChromeOptions()
    options.binary_location = binary
    for flag in ("--headless=new", "--no-sandbox", "--disable-gpu", "--window-size=1400,860"):
        options.add_argument(flag)
    return webdriver.Chrome(service=Service(driver), options=options), None


def click_state(driver, state: int):
    """Click a state's marker on the map (an SVG polygon: dispatched, as a user's click arrives)."""
    from selenium.webdriver.common.by import By

    driver.execute_script("arguments[0].dispatchEvent(new MouseEvent('click', {bubbles: true}))",
                          driver.find_element(By.CSS_SELECTOR, f'#states polygon[data-state="{state}"]'))


def wait_views(driver, count: int, timeout: float = 30):
    """Wait until the state panel shows ``count`` views, every image loaded."""
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    WebDriverWait(driver, timeout).until(lambda d: len(d.find_elements(By.CSS_SELECTOR, "#views img")) == count and all(
        d.execute_script("return arguments[0].complete && arguments[0].naturalWidth > 0", img)
        for img in d.find_elements(By.CSS_SELECTOR, "#views img")))
