# Debian (trixie by default) chroot helpers, sourced (not run) by scripts/py313_env.sh (the Python 3.13 /
# bpy 5.2 test line) and scripts/blender_gui_screenshots.sh (Debian's Blender 4.3 on Xvfb).
# Bash only; the caller sets `set -euo pipefail`. Everything needs root.
#
#   trixie_require_root WHAT           exit 2 with one line unless root
#   trixie_check_network HOST...       exit 2 with one line unless each HOST:port answers
#   trixie_bootstrap CHROOT [SUITE]    debootstrap --variant=minbase SUITE (trixie; once; atomic)
#   trixie_mount CHROOT REPO           bind /proc /sys /dev /dev/pts (/dev/shm) and REPO at /repo
#   trixie_umount_all                  undo what trixie_mount / trixie_bind mounted (for a trap)
#   trixie_private_mounts "$0" "$@"    re-run the caller in its own mount namespace (once), so
#                                      its binds are invisible to other processes and vanish
#                                      with it even when it is killed
TRIXIE_MIRROR=${TRIXIE_MIRROR:-http://deb.debian.org/debian}
TRIXIE_MOUNTED=()

trixie_die() { echo "$(basename "$0"): $*" >&2; exit 2; }

trixie_require_root() {
  [ "$(id -u)" = 0 ] || trixie_die "run as root (${1:-debootstrap, chroot and bind mounts need it})"
}

trixie_check_network() {  # HOST[:PORT]... (port 80 by default)
  local hp host port
  for hp in "$@"; do
    host=${hp%%:*}; port=80; [ "$hp" != "$host" ] && port=${hp##*:}
    timeout 20 bash -c "exec 3<>/dev/tcp/$host/$port" 2>/dev/null ||
      trixie_die "no network: cannot reach $host:$port (needed to build the chroot)"
  done
}

trixie_mirror_host() { local h=${TRIXIE_MIRROR#*://}; echo "${h%%/*}"; }

trixie_bootstrap() {  # CHROOT [SUITE]: a minimal SUITE (trixie) unless one is there (finished)
  local root=$1 suite=${2:-trixie} partial="$1.partial"
  [ -x "$root/usr/bin/apt-get" ] && return 0
  [ -e "$root" ] && [ -n "$(ls -A "$root" 2>/dev/null)" ] &&
    trixie_die "$root exists but holds no Debian system; remove it or choose another path"
  if ! command -v debootstrap >/dev/null; then
    command -v apt-get >/dev/null || trixie_die "debootstrap missing and no apt-get to install it"
    echo "installing debootstrap on the host"
    apt-get install -y -q debootstrap >/dev/null 2>&1 ||
      { apt-get update -q >/dev/null 2>&1 && apt-get install -y -q debootstrap >/dev/null 2>&1; } ||
      trixie_die "cannot install debootstrap on the host (apt-get install debootstrap failed)"
  fi
  trixie_check_network "$(trixie_mirror_host)"
  # Into $root.partial, renamed when complete: an interrupted run never looks finished.
  rm -rf "$partial"
  mkdir -p "$(dirname "$root")"
  echo "debootstrap $suite -> $root (minbase, $TRIXIE_MIRROR)"
  if ! debootstrap --variant=minbase "$suite" "$partial" "$TRIXIE_MIRROR" >"$partial.log" 2>&1; then
    tail -5 "$partial.log" >&2
    trixie_die "debootstrap failed (full log: $partial.log)"
  fi
  rm -f "$partial.log"
  rmdir "$root" 2>/dev/null || true
  mv "$partial" "$root"
}

trixie_bind() {  # SRC DST: bind-mount once, remembered for trixie_umount_all
  mkdir -p "$2"
  if ! mountpoint -q "$2"; then
    mount --bind "$1" "$2"
    TRIXIE_MOUNTED+=("$2")
  fi
}

trixie_mount() {  # CHROOT REPO
  local d
  for d in proc sys dev dev/pts; do trixie_bind "/$d" "$1/$d"; done
  mountpoint -q /dev/shm && trixie_bind /dev/shm "$1/dev/shm"  # multiprocessing semaphores
  trixie_bind "$2" "$1/repo"
  cp /etc/resolv.conf "$1/etc/resolv.conf"
}

trixie_umount_all() {
  local i
  for ((i=${#TRIXIE_MOUNTED[@]}-1; i>=0; i--)); do
    umount "${TRIXIE_MOUNTED[$i]}" 2>/dev/null || umount -l "${TRIXIE_MOUNTED[$i]}" || true
  done
  TRIXIE_MOUNTED=()
}

trixie_private_mounts() {  # "$0" "$@": exec the caller again inside `unshare --mount` (once)
  if [ -z "${TRIXIE_UNSHARED:-}" ] && command -v unshare >/dev/null &&
     unshare --mount --propagation private true 2>/dev/null; then
    export TRIXIE_UNSHARED=1
    exec unshare --mount --propagation private bash "$@"
  fi
}
