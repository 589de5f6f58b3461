"""Headless Chromium driven by Selenium, for the panel's browser tests and its screenshots.

`chromium()` returns a WebDriver on Debian's /usr/bin/chromium and /usr/bin/chromedriver (or
GFLOW_CHROMIUM / GFLOW_CHROMEDRIVER), started offline: no network services, a fresh profile
in a temporary folder, the browser's console log kept for `console_errors`. `missing()` says
why it cannot start (for a test's skip reason), or '' when it can.
"""

from __future__ import annotations

import os
import shutil
import tempfile

CHROMIUM = os.environ.get("GFLOW_CHROMIUM", "/usr/bin/chromium")
CHROMEDRIVER = os.environ.get("GFLOW_CHROMEDRIVER", "/usr/bin/chromedriver")
FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-component-update", "--no-first-run", "--disable-sync", "--disable-dev-shm-usage")


def missing() -> str:
    """Why no browser test can run here ('' when one can)."""
    try:
        import selenium  # noqa: F401
    except ImportError:
        return "selenium is not installed (pip install 'gflow[test]')"
    try:
        import bokeh  # noqa: F401
    except ImportError:
        return "bokeh is not installed (pip install 'gflow[panel]')"
    for path, what in ((CHROMIUM, "chromium"), (CHROMEDRIVER, "chromium-driver")):
        if not os.path.exists(path):
            return f"{path} is missing (sh .ci/install-browser.sh installs {what})"
    return ""


class Browser:
    """One headless Chromium; use as a context manager (its profile folder is removed after)."""

    def __init__(self, width: int = 1280, height: int = 800):
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
        self.profile = tempfile.mkdtemp(prefix="gflow-chromium-")
        opts = webdriver.ChromeOptions()
        opts.binary_location = CHROMIUM
        for flag in FLAGS:
            opts.add_argument(flag)
        opts.add_argument(f"--user-data-dir={self.profile}")
        opts.add_argument(f"--window-size={width},{height}")
        opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
        self.driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)

    def __enter__(self) -> "Browser":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        try:
            self.driver.quit()
        finally:
            shutil.rmtree(self.profile, ignore_errors=True)

    def console_errors(self) -> list[str]:
        """The console's messages of level SEVERE since the last call."""
        return [e["message"] for e in self.driver.get_log("browser") if e.get("level") == "SEVERE"]

    def js(self, code: str, *args):
        return self.driver.execute_script(code, *args)

    def model(self, name: str, attr: str):
        """An attribute of the Bokeh model called name, as the page has it."""
        return self.js("const m = Bokeh.documents[0].get_model_by_name(arguments[0]);"
                       "return m == null ? null : m[arguments[1]];", name, attr)

    def set_model(self, name: str, attr: str, value) -> None:
        """Set an attribute of a Bokeh model in the page, as a person's input does (sent to the server)."""
        self.js("Bokeh.documents[0].get_model_by_name(arguments[0])[arguments[1]] = arguments[2];", name, attr, value)

    def click(self, name: str) -> None:
        """Click the Bokeh button called name (its <button> element, in the view's shadow root)."""
        self.js("const m = Bokeh.documents[0].get_model_by_name(arguments[0]);"
                "Bokeh.index.find_one(m).shadow_el.querySelector('button').click();", name)
