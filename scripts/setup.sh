#!/usr/bin/env bash
# One-time (idempotent) set-up of a fresh Debian 12 / Ubuntu machine for the packing cell.
#
#   1. system libraries: libusb (open3d), the Vulkan loader
#   2. the project venv (.venv) with pinned Python deps and the five Python packages (editable),
#      then the typed interfaces (pack_interfaces, rosidl) built into it
#   3. a Vulkan device SAPIEN's renderer accepts: if none works, Mesa's lavapipe from
#      Debian's bookworm-backports (Mesa >= 24.3; Debian 12's own 22.3 is too old)
#
# Fast when everything is already there: each step checks first and skips itself.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${PACK_VENV:-$ROOT/.venv}"
PY="${PACK_PYTHON:-python3}"
STAMP="$VENV/.pack-setup-stamp"
cd "$ROOT"

log() { printf '[setup] %s\n' "$*"; }

SUDO=""
if [ "$(id -u)" != 0 ]; then SUDO="sudo"; fi

apt_updated=0
apt_install() {
  # Installs the given Debian packages if any is missing; extra apt args via APT_EXTRA.
  local missing=()
  for p in "$@"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q 'install ok installed' || missing+=("$p")
  done
  [ ${#missing[@]} -eq 0 ] && return 0
  if [ $apt_updated = 0 ]; then
    log "apt-get update"
    $SUDO apt-get update -qq
    apt_updated=1
  fi
  log "apt-get install ${missing[*]} ${APT_EXTRA:-}"
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends ${APT_EXTRA:-} "${missing[@]}"
}

# --- 1. system libraries -------------------------------------------------------------
if command -v apt-get >/dev/null; then
  apt_install libusb-1.0-0 libvulkan1 libgomp1 cmake g++ make
else
  log "no apt-get: install libusb-1.0 and a Vulkan loader yourself"
fi

# --- 2. Python venv --------------------------------------------------------------------
req_hash=$(cat requirements.txt packages/*/setup.py packages/*/setup.cfg 2>/dev/null | sha256sum | cut -c1-16)
if [ ! -x "$VENV/bin/python" ]; then
  log "creating venv $VENV"
  "$PY" -m venv "$VENV"
fi
if [ ! -f "$STAMP" ] || [ "$(cat "$STAMP")" != "$req_hash" ]; then
  log "installing Python requirements (torch pinned to the CPU build)"
  "$VENV/bin/python" -m pip install -q --upgrade pip==24.3.1
  # torch first and alone, pinned: a resolver free to pick would fetch a multi-GB CUDA build.
  "$VENV/bin/python" -m pip install -q torch==2.13.0
  "$VENV/bin/python" -m pip install -q -r requirements.txt
  for pkg in pack_msgs_py pack_sim pack_perception pack_affordance pack_cell; do
    "$VENV/bin/python" -m pip install -q --no-deps --no-build-isolation -e "packages/$pkg"
  done
  echo "$req_hash" > "$STAMP"
else
  log "venv up to date"
fi
# The typed interfaces (.msg/.srv/.action) every node speaks: built once, then a digest check.
bash "$ROOT/scripts/build_interfaces.sh" "$VENV"
# The compiled point kernels, into numba's cache (seconds the first time, then a cache check).
"$VENV/bin/python" -c "from pack_affordance.network.point_kernels import warm_up; warm_up()"

# --- 3. Vulkan for SAPIEN's renderer -----------------------------------------------------
vulkan_ok() {
  "$VENV/bin/python" - <<'EOF' >/dev/null 2>&1
import sapien
sapien.render.RenderSystem()
EOF
}

enable_backports() {
  # Derive the backports entry from the machine's own Debian source (no host written here).
  local src=/etc/apt/sources.list.d/debian.sources
  local dst=/etc/apt/sources.list.d/pack-backports.sources
  [ -f "$dst" ] && return 0
  local uri=""
  if [ -f "$src" ]; then
    uri=$(awk '/^URIs:/{u=$2} /^Suites:/{for(i=2;i<=NF;i++) if($i=="bookworm") {print u; exit}}' "$src")
  elif [ -f /etc/apt/sources.list ]; then
    uri=$(awk '$1=="deb" && $3=="bookworm" {print $2; exit}' /etc/apt/sources.list)
  fi
  if [ -z "$uri" ]; then
    log "cannot find the Debian bookworm source to derive backports from"; return 1
  fi
  log "enabling bookworm-backports (derived from $src)"
  printf 'Types: deb\nURIs: %s\nSuites: bookworm-backports\nComponents: main\nSigned-By: /usr/share/keyrings/debian-archive-keyring.gpg\n' \
    "$uri" | $SUDO tee "$dst" >/dev/null
  apt_updated=0
}

if vulkan_ok; then
  log "Vulkan renderer OK"
else
  codename=$(. /etc/os-release && echo "${VERSION_CODENAME:-}")
  if [ "$codename" = bookworm ]; then
    enable_backports
    $SUDO apt-get update -qq; apt_updated=1
    log "installing Mesa lavapipe from bookworm-backports"
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends \
      -t bookworm-backports mesa-vulkan-drivers libvulkan1
  else
    apt_install mesa-vulkan-drivers
  fi
  if vulkan_ok; then
    log "Vulkan renderer OK"
  else
    log "ERROR: SAPIEN finds no Vulkan device (need Mesa >= 24.3 lavapipe or a GPU driver)"
    exit 1
  fi
fi
log "done"
