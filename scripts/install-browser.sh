#!/usr/bin/env bash
# Install the headless browser the browser tests use: Debian's `chromium` at /usr/bin/chromium.
# Idempotent: does nothing when it is already there. Never downloads a browser any other way
# (no `playwright install`). Needs root (apt-get); otherwise it only says why it cannot.
# It always exits 0 so that `./dev test` goes on: without Chromium the browser tests skip with
# a one-line reason, or fail under CI=true (a CI run can never pass without them).
set -euo pipefail

CHROMIUM=/usr/bin/chromium

if [ -x "$CHROMIUM" ]; then
    echo "install-browser: $CHROMIUM already installed ($("$CHROMIUM" --version 2>/dev/null || echo 'version unknown'))"
    exit 0
fi
if [ "$(id -u)" -ne 0 ]; then
    echo "install-browser: $CHROMIUM is missing and this is not root: run 'sudo apt-get install chromium'" >&2
    exit 0
fi
if ! command -v apt-get >/dev/null 2>&1; then
    echo "install-browser: $CHROMIUM is missing and apt-get is not available: install Chromium by hand" >&2
    exit 0
fi
echo "install-browser: installing Debian's chromium package (apt-get)..."
export DEBIAN_FRONTEND=noninteractive
if ! { apt-get update -qq >/dev/null && \
       apt-get install -y -qq --no-install-recommends chromium fonts-dejavu-core >/dev/null; }; then
    echo "install-browser: apt-get could not install chromium (see the messages above)" >&2
    exit 0
fi
if [ -x "$CHROMIUM" ]; then
    echo "install-browser: installed $("$CHROMIUM" --version 2>/dev/null || echo "$CHROMIUM")"
else
    echo "install-browser: apt-get finished but $CHROMIUM is still missing" >&2
fi
