#!/usr/bin/env bash
# Screenshots of the IDOL add-on in a REAL Blender window (issues #6, #14; a developer tool, not run
# by CI or the tests). Debian bookworm's Blender is 3.4, so this runs Debian's Blender from a newer
# Debian in a chroot, on Xvfb with Mesa's software OpenGL (llvmpipe), driven by
# scripts/blender_gui_screenshots.py. What is shown and what does not work there: docs/BLENDER_GUI.md.
#
#   sudo scripts/blender_gui_screenshots.sh            # trixie, Blender 4.3 -> docs/images/blender_gui_*.png
#   sudo POLICY_ONLY=1 scripts/blender_gui_screenshots.sh
#       # only the Preferences shots and the extension-policy check (~1 min with the chroot):
#       # install the zip, Preferences > Add-ons, import idol_core's modules in Blender, the page
#       # again -> docs/images/blender_gui_preferences{,_policy}.png; the warnings Blender computes
#       # are in $RAW/policy/gui_shots.log
#   sudo SUITE=sid scripts/blender_gui_screenshots.sh
#       # Debian sid's Blender 5.2 (Python 3.14) with Debian's python3-* packages: Preferences >
#       # Add-ons, then Reconstruct really pressed in the sidebar (an xdotool click) on the bundled
#       # photo, the modal job followed to its end -> docs/images/blender_gui_5.2_*.png (~10 min)
#
# Needs: root, a Debian/Ubuntu host with network to deb.debian.org (and, for trixie, PyPI), ~3 GB
# (trixie) / ~4 GB (sid) disk for the chroot; for trixie also out/demo/avatar.npz + .venv
# (`make demo`). Environment: SUITE (trixie or sid), CHROOT (default /work/trixie or
# /work/sid-blender, outside the repo), DISPLAY_NUM (99), RAW (the full-size shots, default
# $CHROOT/tmp/idol_gui), APT (sid: 1 = apt-get update + install even when every package is there;
# sid's Release files may be past Valid-Until, so apt runs with Check-Valid-Until=false),
# SHADING (sid: MATERIAL or SOLID for the avatar shot).
# Run time: ~10 min once the chroot exists (software GL: Material Preview takes ~1 min to draw).
set -euo pipefail

REPO=$(cd "$(dirname "$0")/.." && pwd)
SUITE=${SUITE:-trixie}
case $SUITE in
  trixie) CHROOT=${CHROOT:-/work/trixie} ;;
  sid) CHROOT=${CHROOT:-/work/sid-blender} ;;
  *) echo "SUITE must be trixie or sid (not $SUITE)" >&2; exit 2 ;;
esac
DISPLAY_NUM=${DISPLAY_NUM:-99}
RAW_IN=/tmp/idol_gui                      # inside the chroot
RAW=${RAW:-$CHROOT$RAW_IN}
IMAGES=$REPO/docs/images
PHOTO=/repo/examples/photos/pose2sim_cam01_frame000.jpg
FRAME=${FRAME:-459}

# shellcheck source=scripts/trixie_chroot.sh
source "$REPO/scripts/trixie_chroot.sh"   # the bootstrap and bind mounts, shared with py313_env.sh
trixie_require_root "debootstrap, chroot, mounts"
[ "$SUITE" = sid ] || [ -f "$REPO/out/demo/avatar.npz" ] ||
  { echo "out/demo/avatar.npz missing: run \`make demo\` first" >&2; exit 2; }

# ------------------------------------------------------------------ the chroot
trixie_bootstrap "$CHROOT" "$SUITE"
cleanup() {
  [ -n "${XVFB_PID:-}" ] && kill "$XVFB_PID" 2>/dev/null || true
  trixie_umount_all
}
trap cleanup EXIT
trixie_mount "$CHROOT" "$REPO"   # /proc /sys /dev /dev/pts (/dev/shm), the checkout at /repo
in_chroot() { chroot "$CHROOT" env HOME=/root PYTHONDONTWRITEBYTECODE=1 DISPLAY=":$DISPLAY_NUM" PATH=/usr/sbin:/usr/bin:/sbin:/bin bash -c "$1"; }

# Blender + X + screenshot tools, then the add-on's dependencies as far as Debian has them
# (trixie: torch 2.6 CPU, scipy, trimesh, safetensors, OpenImageIO 2.5, tqdm: Python 3.13 builds).
# (POLICY_ONLY reuses an existing chroot's packages as they are.)
SID_PACKAGES="blender xvfb xauth xdotool x11-apps imagemagick libgl1-mesa-dri libglx-mesa0 \
  python3-numpy python3-torch python3-scipy python3-trimesh python3-safetensors python3-openimageio python3-tqdm \
  python3-opencv python3-pip"
if [ "$SUITE" = sid ]; then
  # sid: Blender 5.2 on Python 3.14; every module the add-on needs from Debian (cv2: python3-opencv).
  if [ "${APT:-0}" = 1 ] || ! in_chroot "dpkg -s $SID_PACKAGES >/dev/null 2>&1"; then
    in_chroot "export DEBIAN_FRONTEND=noninteractive; apt-get -o Acquire::Check-Valid-Until=false update -q &&
      apt-get -o Acquire::Check-Valid-Until=false install -y -q --no-install-recommends $SID_PACKAGES"
  fi
elif [ "${POLICY_ONLY:-0}" != 1 ] || [ ! -x "$CHROOT/usr/bin/blender" ]; then
in_chroot 'export DEBIAN_FRONTEND=noninteractive; apt-get update -q && apt-get install -y -q --no-install-recommends \
  blender xvfb xauth xdotool x11-apps imagemagick libgl1-mesa-dri libglx-mesa0 \
  python3-numpy python3-torch python3-scipy python3-trimesh python3-safetensors python3-openimageio python3-tqdm \
  python3-pip python3-matplotlib python3-absl python3-cffi python3-certifi libportaudio2'
fi
VER=$(in_chroot 'blender --version 2>/dev/null' | sed -n 's/^Blender \([0-9]*\.[0-9]*\).*/\1/p' | head -1)
echo "Blender $VER"
SITE=/root/.config/blender/$VER/extensions/.user/user_default/idol_blender/site-packages

# ------------------------------------------------------------------ the add-on as an extension
in_chroot 'cd /repo && python3 build_addon.py --output-dir /tmp/idol_dist'
ZIP=$(in_chroot 'ls /tmp/idol_dist/idol_blender-*.zip' | tail -1)
# Remove first (this also empties the extension's private site-packages), then install + enable.
in_chroot 'blender --command extension remove user_default.idol_blender >/dev/null 2>&1 || true'
in_chroot "blender --command extension install-file -r user_default -e $ZIP"

start_xvfb() {
  chroot "$CHROOT" Xvfb ":$DISPLAY_NUM" -screen 0 1920x1080x24 -nolisten tcp >/dev/null 2>&1 &
  XVFB_PID=$!
  sleep 3
}
png() { in_chroot "convert $1 $2 -strip +dither -colors 256 PNG8:$3"; }
POLICY_CROP="-crop 1000x520+0+60 +repage"

if [ "$SUITE" = sid ]; then
  # A new file with the default cube deleted, saved (a .blend on the command line: no splash
  # screen), then one Blender session: Preferences > Add-ons, the sidebar with the photo picked,
  # Reconstruct clicked, the modal job followed, the avatar framed.
  SHADING=${SHADING:-MATERIAL}
  P=$RAW_IN/press
  rm -rf "$RAW/press"; mkdir -p "$RAW/press"
  in_chroot "blender --background --factory-startup --python-exit-code 1 --python-expr \"import bpy
bpy.data.objects.remove(bpy.data.objects['Cube'])
bpy.ops.wm.save_as_mainfile(filepath='$P/start.blend')\" >/dev/null"
  start_xvfb
  in_chroot "cd /tmp && timeout 1500 blender $P/start.blend --python /repo/scripts/blender_gui_screenshots.py -- \
    --out $P --photo $PHOTO --shots prefs,get_extensions,press --shading $SHADING --settle ${SETTLE:-15} \
    --progress-after ${PROGRESS_AFTER:-25} --final-settle ${FINAL_SETTLE:-90} --zoom 1.8" 2>&1 | tee "$RAW/press/blender.log" | grep -E "gui-shots|Error|error" || true
  grep -q "\] done$" "$RAW/press/gui_shots.log" || { echo "the Blender session failed: $RAW/press/gui_shots.log" >&2; exit 1; }
  # docs/images: 1600 px wide (or 1:1 crops), 256 colours; < 400 KB each.
  I=/repo/docs/images/blender_gui_5.2
  png "$P/blender_gui_preferences.png" "-crop 1920x860+0+0 +repage -resize 1600x" "${I}_preferences.png"
  png "$P/blender_gui_ready.png" "-resize 1600x" "${I}_sidebar_ready.png"
  png "$P/blender_gui_progress.png" "-resize 1600x" "${I}_progress.png"
  # The status bar once a second after the job ended, one row each.
  in_chroot "cd $P && for i in 1 2 3 4 5 6; do convert blender_gui_done_\$i.png -crop 1920x30+0+1050 +repage done_row_\$i.png; done &&
    convert done_row_[1-6].png -append -strip +dither -colors 256 PNG8:${I}_status_done.png"
  png "$P/blender_gui_get_extensions.png" "-crop 1920x340+0+0 +repage -resize 1600x" "${I}_get_extensions.png"
  png "$P/blender_gui_reconstructed_solid.png" "-resize 1600x" "${I}_reconstructed_solid.png"
  png "$P/blender_gui_reconstructed.png" "-resize 1600x" "${I}_reconstructed.png"
  ls -la "$IMAGES"/blender_gui_5.2_*.png
  exit 0
fi

if [ "${POLICY_ONLY:-0}" = 1 ]; then
  mkdir -p "$RAW"
  start_xvfb
  # The scene of an earlier full run if there is one (else the startup file), the add-on enabled
  # as installed; idol_core's modules imported from the wheel Blender installed, then the
  # Add-ons page and the policy warnings.
  BLEND=""; [ -f "$RAW/scene_43.blend" ] && BLEND=$RAW_IN/scene_43.blend
  in_chroot "cd /tmp && timeout 600 blender $BLEND --python /repo/scripts/blender_gui_screenshots.py -- \
    --out $RAW_IN/policy --photo $PHOTO --shots prefs,prefs_again --import-core --settle 10"
  grep -E "idol_core|policy" "$RAW/policy/gui_shots.log"
  png "$RAW_IN/policy/blender_gui_preferences.png" "-crop 1920x860+0+0 +repage -resize 1600x" \
    /repo/docs/images/blender_gui_preferences.png
  png "$RAW_IN/policy/blender_gui_preferences_again.png" "$POLICY_CROP" \
    /repo/docs/images/blender_gui_preferences_policy.png
  ls -la "$IMAGES"/blender_gui_preferences*.png
  exit 0
fi

# ------------------------------------------------------------------ the scene, built by Blender 4.3
# out/demo/scene.blend (bpy 5.0) does not open in 4.3 ("incomplete header, may be from a newer
# version of Blender"), so the add-on's own runner builds it again here: rig + splats + the
# bundled CMU clip retargeted and baked.
mkdir -p "$RAW"
in_chroot "cd /repo && blender --background --factory-startup --python-exit-code 1 --python idol_blender/runner.py -- \
  build-scene --avatar out/demo/avatar.npz --name demo --motion examples/motion/cmu_01_01.bvh --fps 30 \
  -o $RAW_IN/scene_43.blend"

# ------------------------------------------------------------------ X server
start_xvfb

shots() {  # shots OUT_SUBDIR SHOTS [more args]
  local sub=$1 list=$2; shift 2
  in_chroot "cd /tmp && timeout 900 blender $RAW_IN/scene_43.blend --python /repo/scripts/blender_gui_screenshots.py -- \
    --out $RAW_IN/$sub --photo $PHOTO --frame $FRAME --shots $list $*"
}

# A: Debian's packages only: everything but mediapipe is found (the pinned mediapipe 0.10.21 has
# no Python 3.13 wheel), so the panel shows the dependency box only.
shots before prefs,sidebar --settle 10

# B: the newest mediapipe on PyPI (0.10.35, py3-none) in the extension's private folder: every
# required module is found, so the full panel draws; Reconstruct then fails in the body fit
# (0.10.35 no longer has the legacy `mediapipe.solutions` API that idol_core.fit.detect uses).
# Downloaded by the project venv's pip for Python 3.13 (the chroot's Python 3.13 rejects some
# TLS-inspecting proxies' CA certificates: VERIFY_X509_STRICT), installed offline in the chroot.
WHEELS=$CHROOT/tmp/idol_wheels
rm -rf "$WHEELS"
"$REPO/.venv/bin/python" -m pip download -q --no-deps --only-binary :all: --python-version 3.13 \
  --platform manylinux_2_28_x86_64 --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64 \
  -d "$WHEELS" mediapipe==0.10.35 'flatbuffers~=25.9' 'sounddevice~=0.5' opencv-contrib-python==4.11.0.86
in_chroot "python3 -m pip install -q --root-user-action=ignore --break-system-packages --no-index --no-deps \
  --target $SITE /tmp/idol_wheels/*.whl"
shots after sidebar,viewport,reconstruct,prefs_again --import-core --shading MATERIAL --settle 30

# ------------------------------------------------------------------ docs/images (<= ~300 KB each)
# Full window 1920x1080 -> 1600 px wide, 256 colours; the panel/status crops stay 1:1.
png "$RAW_IN/after/blender_gui_sidebar.png" "-resize 1600x" /repo/docs/images/blender_gui_sidebar.png
png "$RAW_IN/after/blender_gui_viewport.png" "-resize 1600x" /repo/docs/images/blender_gui_viewport.png
png "$RAW_IN/before/blender_gui_preferences.png" "-crop 1920x860+0+0 +repage -resize 1600x" \
  /repo/docs/images/blender_gui_preferences.png
png "$RAW_IN/before/blender_gui_sidebar.png" "-crop 640x300+1280+80 +repage" \
  /repo/docs/images/blender_gui_sidebar_missing_mediapipe.png
png "$RAW_IN/after/blender_gui_reconstruct.png" "-crop 1920x100+0+980 +repage -resize 1600x" \
  /repo/docs/images/blender_gui_reconstruct_error.png
png "$RAW_IN/after/blender_gui_preferences_again.png" "$POLICY_CROP" \
  /repo/docs/images/blender_gui_preferences_policy.png
ls -la "$IMAGES"/blender_gui_*.png
