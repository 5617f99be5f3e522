#!/usr/bin/env bash
# Debian packages the twin needs: for off-screen rendering, EGL with Mesa's software renderer (llvmpipe) and OSMesa
# as the alternative backend; for firmware in the loop (firmware/, tests/test_firmware_sim.py), the AVR toolchain,
# the Arduino AVR core and the simavr simulator with its headers (libsimavr-dev pulls in libsimavrparts1, which
# the project's own simulator host no longer uses).
# Installs only what is missing; needs root (or sudo) to install.
set -euo pipefail
packages=(libegl1 libegl-mesa0 libgl1-mesa-dri libosmesa6
          gcc-avr binutils-avr avr-libc arduino-core-avr simavr libsimavr-dev)
missing=()
for package in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$package" 2>/dev/null | grep -q "install ok installed" || missing+=("$package")
done
[ ${#missing[@]} -eq 0 ] && exit 0
command -v apt-get >/dev/null || { echo "install these packages with your package manager: ${missing[*]}" >&2; exit 1; }
sudo=""; [ "$(id -u)" -ne 0 ] && sudo="sudo"
echo "installing Debian packages: ${missing[*]}"
$sudo apt-get update -qq
DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
