#!/bin/sh
# Headless Chromium and chromedriver for the demo page's end-to-end test
# (tests/test_demo_page.py). Idempotent and quiet: does nothing when both are present.
# Never fails the build: when they cannot be installed (no root, no apt, no network)
# it says so and exits 0, and the test skips with the same reason.
set -u

CHROMIUM=/usr/bin/chromium
DRIVER=/usr/bin/chromedriver

if [ -x "$CHROMIUM" ] && [ -x "$DRIVER" ]; then
    exit 0
fi

if ! command -v apt-get >/dev/null 2>&1; then
    echo "install_browser: apt-get not found; install chromium and chromedriver yourself" \
         "(the demo page e2e test will be skipped)."
    exit 0
fi

SUDO=""
if [ "$(id -u)" -ne 0 ]; then
    if command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null; then
        SUDO="sudo -n"
    else
        echo "install_browser: not root and no passwordless sudo; run" \
             "'apt-get install chromium chromium-driver' as root" \
             "(the demo page e2e test will be skipped)."
        exit 0
    fi
fi

echo "install_browser: installing chromium and chromium-driver (Debian packages)..."
export DEBIAN_FRONTEND=noninteractive
LOG=$(mktemp)
if $SUDO apt-get install -y -q --no-install-recommends chromium chromium-driver >"$LOG" 2>&1 \
   || { $SUDO apt-get update -q >>"$LOG" 2>&1 \
        && $SUDO apt-get install -y -q --no-install-recommends chromium chromium-driver \
           >>"$LOG" 2>&1; }; then
    if [ -x "$CHROMIUM" ] && [ -x "$DRIVER" ]; then
        echo "install_browser: installed $("$CHROMIUM" --version 2>/dev/null)."
    else
        echo "install_browser: apt-get ran but $CHROMIUM or $DRIVER is still missing" \
             "(the demo page e2e test will be skipped)."
    fi
else
    echo "install_browser: apt-get could not install chromium/chromium-driver" \
         "(the demo page e2e test will be skipped). Last lines of the log:"
    tail -n 5 "$LOG"
fi
rm -f "$LOG"
exit 0
