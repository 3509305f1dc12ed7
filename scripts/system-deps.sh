#!/bin/sh
# Installs the Debian packages the app and its tests need, only where missing.
# chromium: the real browser the web tests drive through Playwright.
# libusb-1.0-0: a shared library open3d (the align stage's ICP) loads at import.
set -eu
PACKAGES="chromium libusb-1.0-0"
missing=""
for pkg in $PACKAGES; do
    dpkg -s "$pkg" >/dev/null 2>&1 || missing="$missing $pkg"
done
[ -z "$missing" ] && exit 0
if [ "$(id -u)" -ne 0 ]; then
    echo "missing Debian packages:$missing (run: sudo apt-get install$missing)" >&2
    exit 1
fi
echo "installing Debian packages:$missing" >&2
apt-get update -q >/dev/null
DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends $missing >/dev/null
