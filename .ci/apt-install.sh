#!/bin/sh
# Installs Debian packages for the tests, quietly and only where missing:
#   sh .ci/apt-install.sh LABEL PACKAGE...
# It does nothing when every package is installed, and runs `apt-get update` only when the
# package lists do not know a missing package (or an install from stale lists fails).
# With NEED_BUILD_TOOLS=1 it also installs build-essential where make or g++ is missing.
set -eu
label=$1
shift
PACKAGES="$*"

missing=""
for package in $PACKAGES; do
    if ! dpkg-query -W -f='${Status}' "$package" 2>/dev/null | grep -q "install ok installed"; then
        missing="$missing $package"
    fi
done
if [ "${NEED_BUILD_TOOLS:-0}" = 1 ] && { ! command -v make >/dev/null 2>&1 || ! command -v g++ >/dev/null 2>&1; }; then
    missing="$missing build-essential"
fi
[ -z "$missing" ] && exit 0

export DEBIAN_FRONTEND=noninteractive
if [ "$(id -u)" -eq 0 ]; then
    SUDO=""
else
    SUDO="sudo env DEBIAN_FRONTEND=noninteractive"   # sudo would drop the variable
fi

# apt's output is kept out of the way and shown only when a step fails.
log=$(mktemp)
trap 'rm -f "$log"' EXIT
quietly() {
    if ! "$@" >"$log" 2>&1; then
        cat "$log" >&2
        return 1
    fi
}
apt_update() {
    quietly $SUDO apt-get update -qq
}
apt_install() {
    # shellcheck disable=SC2086  # $missing is a list of package names
    quietly $SUDO apt-get install -y -qq --no-install-recommends $missing
}

need_update=0
for package in $missing; do
    if ! apt-cache show "$package" >/dev/null 2>&1; then
        need_update=1
    fi
done
if [ "$need_update" -eq 1 ]; then
    apt_update
fi
if ! apt_install; then
    echo "$label: retrying after apt-get update" >&2
    apt_update
    apt_install
fi
echo "$label: installed$missing"
