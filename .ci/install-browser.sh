#!/bin/sh
# Installs what the live panel's browser tests (tests/test_panel_browser.py) need on
# Debian/Ubuntu: headless Chromium and its WebDriver. Without them those tests skip.
set -eu
exec sh "$(dirname "$0")/apt-install.sh" install-browser chromium chromium-driver
