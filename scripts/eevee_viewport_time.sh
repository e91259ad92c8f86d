#!/usr/bin/env bash
# The Gaussian mode's viewport frame time in a real Blender window: Debian sid's Blender 5.2
# (the chroot of `SUITE=sid scripts/blender_gui_screenshots.sh`) on Xvfb with Mesa's software
# OpenGL (llvmpipe). Run as root, in its own mount namespace (nothing mounted outside it):
#
#   sudo scripts/eevee_viewport_time.sh SCENE.blend OUT_DIR [draws [noimage]]
#
# SCENE.blend: e.g. `benchmarks/blender_eevee_bench.py --save` (camera, Gaussian mode).
# Environment: CHROOT (default /work/sid-blender), DISPLAY_NUM (default 117).
set -euo pipefail
REPO=$(cd "$(dirname "$0")/.." && pwd)
CHROOT=${CHROOT:-/work/sid-blender}
DISPLAY_NUM=${DISPLAY_NUM:-117}
BLEND=$(realpath "$1"); OUT=$(realpath -m "$2"); DRAWS=${3:-8}; IMAGE=${4:-image}
# shellcheck source=scripts/trixie_chroot.sh
source "$REPO/scripts/trixie_chroot.sh"
trixie_require_root "chroot and bind mounts"
trixie_private_mounts "$0" "$@"
trap trixie_umount_all EXIT
trixie_mount "$CHROOT" "$REPO"
mkdir -p "$OUT" "$CHROOT/tmp/eevee_vt"
cp "$BLEND" "$CHROOT/tmp/eevee_vt/scene.blend"
chroot "$CHROOT" Xvfb ":$DISPLAY_NUM" -screen 0 1280x1024x24 -nolisten tcp >/dev/null 2>&1 &
XVFB=$!
trap 'kill $XVFB 2>/dev/null; trixie_umount_all' EXIT
sleep 3
chroot "$CHROOT" env HOME=/root DISPLAY=":$DISPLAY_NUM" PATH=/usr/sbin:/usr/bin:/sbin:/bin \
  timeout 1500 blender /tmp/eevee_vt/scene.blend --python /repo/scripts/eevee_viewport_time.py -- /tmp/eevee_vt "$DRAWS" "$IMAGE" 2>&1 |
  grep -E "eevee-viewport|Error|error" || true
cp "$CHROOT/tmp/eevee_vt/viewport_time.json" "$OUT/"
[ "$IMAGE" = noimage ] || cp "$CHROOT/tmp/eevee_vt/viewport.png" "$OUT/"
rm -rf "$CHROOT/tmp/eevee_vt"
cat "$OUT/viewport_time.json"
