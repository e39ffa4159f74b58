#!/bin/sh
# System packages lopf needs beside its Python wheels. Installs what is missing when we are root with apt-get;
# otherwise prints the one command to run.
#   scripts/setup_system.sh          runtime: libusb-1.0-0 (open3d's import needs it)
#   scripts/setup_system.sh --test   also the official ROS 1 bag library, to test our reader against its bags
set -u
missing=""
ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0' || missing="libusb-1.0-0"
if [ "${1:-}" = "--test" ]; then
  /usr/bin/python3 -c 'import rosbag, sensor_msgs.msg' >/dev/null 2>&1 || missing="$missing python3-rosbag python3-sensor-msgs"
fi
missing=$(echo $missing)
[ -z "$missing" ] && exit 0
if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
  echo "lopf: installing Debian packages: $missing"
  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $missing >/dev/null) && exit 0
  echo "lopf: apt-get could not install: $missing" >&2
fi
case "$missing" in
  *libusb*) echo "lopf: missing system library libusb-1.0 (needed by open3d). Run: sudo apt-get install -y $missing" >&2; exit 1 ;;
  *) echo "lopf: tests that need the official ROS 1 bag library will be skipped. To run them: sudo apt-get install -y $missing" >&2 ;;
esac
exit 0
