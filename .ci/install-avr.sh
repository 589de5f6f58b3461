#!/bin/sh
# Installs what `make -C firmware` and tests/firmware need on Debian/Ubuntu: the AVR
# toolchain, Debian's Arduino AVR core and simavr, and the native compiler and make that
# build the host tests and the simavr harness.
set -eu
NEED_BUILD_TOOLS=1 exec sh "$(dirname "$0")/apt-install.sh" install-avr \
    gcc-avr avr-libc arduino-core-avr simavr libsimavr-dev libsimavrparts1
