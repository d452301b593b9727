"""Loads web-status's live page in headless Chromium and watches its plots update.

    python3 live_page.py BASE_URL STATION_ID SCREENSHOT.png TIMEOUT_S

Drives Debian's `chromium` through its `chromedriver` (Selenium from PyPI; the driver path is
given, so Selenium downloads nothing). Waits until the card of STATION_ID shows `engaged`
and the page has drawn its plots with data at least five times (the page counts redraws in
`body[data-plot-updates]`, one per server-sent event with a trace), checks the count keeps
rising, saves a screenshot and prints one JSON document of what it saw.
"""

import json
import shutil
import sys
import time

from selenium import webdriver
from selenium.webdriver.chrome.service import Service
from selenium.webdriver.common.by import By


def main():
    base, station, screenshot, timeout_s = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4])
    options = webdriver.ChromeOptions()
    for arg in ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                "--window-size=1240,1000"]:
        options.add_argument(arg)
    # Return from get() once the document is parsed: the page's event stream never "loads".
    options.page_load_strategy = "eager"
    options.binary_location = shutil.which("chromium") or "/usr/bin/chromium"
    service = Service(executable_path=shutil.which("chromedriver") or "/usr/bin/chromedriver")
    launched = time.monotonic()
    driver = webdriver.Chrome(service=service, options=options)
    out = {"engaged": False, "updates": [], "launch_seconds": time.monotonic() - launched}
    try:
        started = time.monotonic()
        driver.get(base + "/")
        out["get_seconds"] = time.monotonic() - started
        deadline = time.monotonic() + timeout_s
        updates = lambda: int(driver.find_element(By.TAG_NAME, "body").get_attribute("data-plot-updates") or 0)
        while time.monotonic() < deadline:
            cards = driver.find_elements(By.CSS_SELECTOR, ".card")
            states = {c.find_element(By.CSS_SELECTOR, "h2 span").text: c.find_element(By.CSS_SELECTOR, ".state").text
                      for c in cards}
            out["states"] = states
            if states.get(station, "").startswith("engaged") and updates() >= 5:
                out["engaged"] = True
                out["seconds_to_engaged"] = time.monotonic() - started
                break
            time.sleep(0.2)
        first = updates()
        time.sleep(1.5)
        out["updates"] = [first, updates()]
        out["title"] = driver.title
        out["figures"] = [e.text for e in driver.find_elements(By.CSS_SELECTOR, ".figures")]
        driver.save_screenshot(screenshot)
    finally:
        driver.quit()
    print(json.dumps(out))


if __name__ == "__main__":
    main()
