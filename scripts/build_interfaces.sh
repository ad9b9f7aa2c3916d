#!/usr/bin/env bash
# Builds the typed interface package (packages/pack_interfaces: .msg/.srv/.action) with rosidl
# from the ROS 2 PyPI wheels in the venv, and installs it into the venv's prefix, where rclpy and
# the wheels' start-up hook find it (lib/ is on the library path, the Python part in site-packages).
#
#   bash scripts/build_interfaces.sh [VENV]     (scripts/setup.sh runs it; seconds when up to date)
#
# In an ordinary Jazzy workspace, `colcon build` builds the same package without this script.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${1:-${PACK_VENV:-$ROOT/.venv}}"
PKG="$ROOT/packages/pack_interfaces"
BUILD="$ROOT/build/pack_interfaces"
STAMP="$VENV/.pack-interfaces-stamp"
FIXES="$ROOT/scripts/interfaces/wheel_prefix_fixes.cmake"

log() { printf '[interfaces] %s\n' "$*"; }

# Rebuilt when a definition, the build files or the venv's Python change.
digest=$( (cd "$PKG" && find . -type f \( -name '*.msg' -o -name '*.srv' -o -name '*.action' \
  -o -name CMakeLists.txt -o -name package.xml \) | sort | xargs sha256sum; sha256sum "$FIXES";
  readlink -f "$VENV/bin/python") | sha256sum | cut -c1-16)
if [ -f "$STAMP" ] && [ "$(cat "$STAMP")" = "$digest" ] \
  && "$VENV/bin/python" -c "import pack_interfaces.action" 2>/dev/null; then
  log "pack_interfaces up to date"
  exit 0
fi

if ! command -v cmake >/dev/null || ! command -v c++ >/dev/null; then
  log "ERROR: building pack_interfaces needs cmake and a C/C++ compiler (apt-get install cmake g++)"
  exit 1
fi

log "building pack_interfaces (rosidl from the venv's ROS 2 wheels; about 40 s)"
start=$(date +%s)
export AMENT_PREFIX_PATH="$VENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
export PATH="$VENV/bin:$PATH"
rm -rf "$BUILD"
mkdir -p "$BUILD"
cmake -S "$PKG" -B "$BUILD" -DCMAKE_BUILD_TYPE=Release -DBUILD_TESTING=OFF \
  -DCMAKE_PROJECT_INCLUDE="$FIXES" -DCMAKE_INSTALL_PREFIX="$VENV" -DCMAKE_PREFIX_PATH="$VENV" \
  -DPython3_EXECUTABLE="$VENV/bin/python" >"$BUILD/configure.log" 2>&1 \
  || { tail -40 "$BUILD/configure.log"; log "ERROR: configuring pack_interfaces failed ($BUILD/configure.log)"; exit 1; }
cmake --build "$BUILD" -j "$(nproc)" >"$BUILD/build.log" 2>&1 \
  || { tail -40 "$BUILD/build.log"; log "ERROR: building pack_interfaces failed ($BUILD/build.log)"; exit 1; }
cmake --install "$BUILD" >"$BUILD/install.log" 2>&1 \
  || { tail -20 "$BUILD/install.log"; log "ERROR: installing pack_interfaces failed"; exit 1; }
"$VENV/bin/python" -c "import pack_interfaces.msg, pack_interfaces.srv, pack_interfaces.action"
echo "$digest" > "$STAMP"
log "pack_interfaces built and installed into $VENV in $(( $(date +%s) - start )) s"
