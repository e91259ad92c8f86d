#!/usr/bin/env bash
# The Python 3.13 test line (issue #14): the core tests and the add-on tests on Python 3.13,
# numpy 2 and the `bpy==5.2.3` module (Blender 5.2 LTS), in a Debian trixie chroot, since
# Debian 12 has no Python 3.13. The pinned 3.11 line stays `make test` (.venv, bpy 5.0.1).
#
#   sudo scripts/py313_env.sh setup           # make the chroot + environment, or reuse them
#   sudo scripts/py313_env.sh test            # setup, then `pytest tests` and `pytest addon_tests`
#   sudo scripts/py313_env.sh test addon_tests/test_scene_build.py -k splat   # one pytest run
#   sudo scripts/py313_env.sh run python -c 'import bpy; print(bpy.app.version)'
#   sudo scripts/py313_env.sh shell           # a shell inside, in /repo
#   sudo scripts/py313_env.sh status          # where the chroot is and whether it is set up
#
# What is inside: Debian trixie (minbase, debootstrap from deb.debian.org) with Debian's Python
# 3.13, numpy 2.2, torch 2.6 (a CPU build: PyPI's Linux torch is a multi-GB CUDA build, never
# pip-installed here), scipy, safetensors, av, matplotlib, pytest ...; then a venv
# (/opt/idol-py313, --system-site-packages) with what Debian lacks or has too old for
# pyproject's ranges, pinned in requirements-py313-test.txt (bpy 5.2.3, OpenImageIO 3.0,
# opencv-python-headless 4.11, smplx, ...), installed --no-deps and checked with `pip check`.
# The checkout is bound at /repo and installed editable there, as in .venv.
#
# Environment: IDOL_PY313_CHROOT (default /work/py313-trixie; outside the repo, ~3.5 GB),
# IDOL_PY313_CA_BUNDLE (CA certificates pip uses inside; default the host's
# /etc/ssl/certs/ca-certificates.crt, so a TLS-inspecting proxy the host trusts works),
# TRIXIE_MIRROR (http://deb.debian.org/debian). IDOL_*, PYTEST_ADDOPTS and OMP_NUM_THREADS
# are passed through to the commands run inside.
# Idempotent: a stamp in the chroot (a hash of the package list, the lock file and this script's
# SETUP_VERSION) makes a second setup a no-op that needs no network. Every mount is made in this
# script's own mount namespace and undone on exit (trap), so nothing stays mounted.
# Needs: root, a Debian/Ubuntu host (debootstrap is apt-installed when missing), network to
# deb.debian.org and pypi.org for the first setup. First setup: 2 min 15 s here (2 cores:
# debootstrap 28 s, apt 89 s, pip 17 s; ~1 GB downloaded); later ones: 0.1 s, offline.
set -euo pipefail

REPO=$(cd "$(dirname "$0")/.." && pwd)
# shellcheck source=scripts/trixie_chroot.sh
source "$REPO/scripts/trixie_chroot.sh"

CHROOT=${IDOL_PY313_CHROOT:-/work/py313-trixie}
VENV=/opt/idol-py313                      # inside the chroot
LOCK=requirements-py313-test.txt          # in the repo
SETUP_VERSION=1                           # bump when the setup below changes
STAMP=$CHROOT/.idol-py313-stamp
EDITABLE_STAMP=$CHROOT/.idol-py313-editable
CA_IN=/etc/ssl/certs/idol-host-ca-bundle.crt
CA_HOST=${IDOL_PY313_CA_BUNDLE:-/etc/ssl/certs/ca-certificates.crt}

# Debian trixie packages: Python 3.13 + everything the tests need that Debian has new enough,
# a C++ compiler (idol_core's rasterizer builds on first use, as on the host), and the shared
# libraries the bpy wheel links against (headless: X11/GL stubs, no display).
APT_PACKAGES=(
  python3 python3-venv python3-pip ca-certificates g++
  python3-numpy python3-torch python3-scipy python3-safetensors
  python3-tqdm python3-av python3-matplotlib python3-pytest
  python3-requests python3-zstandard cython3 python3-attr python3-typing-extensions python3-setuptools
  libx11-6 libxrender1 libxxf86vm1 libxfixes3 libxi6 libxkbcommon0 libsm6 libice6 libgl1 libegl1
  libgomp1 libwayland-client0 libdecor-0-0 libxcursor1 libxinerama1 libxrandr2
)

usage() { sed -n '2,12p' "$0" | sed 's/^# \{0,1\}//'; }

cmd=${1:-}
case "$cmd" in
  setup|test|run|shell|status) shift ;;
  -h|--help|help) usage; exit 0 ;;
  "") usage >&2; exit 2 ;;
  *) trixie_die "unknown command '$cmd' (setup, test, run, shell or status; --help)" ;;
esac

stamp_value() {
  { echo "setup $SETUP_VERSION"; printf '%s\n' "${APT_PACKAGES[@]}"; cat "$REPO/$LOCK"; } | sha256sum | cut -d' ' -f1
}

if [ "$cmd" = status ]; then
  if [ -f "$STAMP" ] && [ "$(cat "$STAMP")" = "$(stamp_value)" ]; then echo "$CHROOT: set up"
  elif [ -x "$CHROOT/usr/bin/apt-get" ]; then echo "$CHROOT: chroot present, environment not (or not current): run setup"
  else echo "$CHROOT: absent"; fi
  exit 0
fi

trixie_require_root
[ -f "$REPO/$LOCK" ] || trixie_die "$LOCK missing from the checkout"
case "$CHROOT" in "$REPO"|"$REPO"/*) trixie_die "IDOL_PY313_CHROOT must lie outside the repository ($CHROOT)" ;; esac
trixie_private_mounts "$0" "$cmd" "$@"
trap trixie_umount_all EXIT

# Run a command line inside: clean environment, the venv first on PATH.
in_chroot() {  # in_chroot [--cwd DIR] CMD-LINE
  local cwd=/repo
  if [ "$1" = --cwd ]; then cwd=$2; shift 2; fi
  local pass=() v
  for v in $(compgen -e); do
    case "$v" in IDOL_PY313_*) ;; IDOL_*|PYTEST_ADDOPTS|OMP_NUM_THREADS) pass+=("$v=${!v}") ;; esac
  done
  [ -s "$CHROOT$CA_IN" ] && pass+=("PIP_CERT=$CA_IN" "SSL_CERT_FILE=$CA_IN" "REQUESTS_CA_BUNDLE=$CA_IN")
  # USE_LIBUV=0: Debian's python3-torch is built without libuv, which torch.distributed's TCPStore
  # asks for by default (PyPI's torch, what the add-on installs, has it).
  chroot "$CHROOT" env -i HOME=/root LANG=C.UTF-8 TERM="${TERM:-dumb}" PYTHONDONTWRITEBYTECODE=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_ROOT_USER_ACTION=ignore USE_LIBUV=0 \
    PATH="$VENV/bin:/usr/sbin:/usr/bin:/sbin:/bin" "${pass[@]}" bash -c "cd $cwd && $1"
}

copy_ca() {  # the host's CA certificates for pip inside (none: the chroot's own ca-certificates)
  if [ -s "$CA_HOST" ]; then mkdir -p "$CHROOT$(dirname "$CA_IN")"; cp "$CA_HOST" "$CHROOT$CA_IN"; fi
}

# The checkout installed editable (as in .venv: `pip install --no-deps -e .`, a finder for
# idol_core / idol_blender at /repo), again whenever pyproject.toml changes. Offline.
editable() {
  local want
  want=$(sha256sum "$REPO/pyproject.toml" | cut -d' ' -f1)
  [ -f "$EDITABLE_STAMP" ] && [ "$(cat "$EDITABLE_STAMP")" = "$want" ] && return 0
  in_chroot "python -m pip install -q --no-deps --no-build-isolation --no-index -e /repo" ||
    trixie_die "pip install -e /repo failed in the chroot (see above)"
  echo "$want" > "$EDITABLE_STAMP"
}

setup() {
  local want t0 t
  want=$(stamp_value)
  if [ -f "$STAMP" ] && [ "$(cat "$STAMP")" = "$want" ]; then
    trixie_mount "$CHROOT" "$REPO"
    copy_ca
    editable
    return 0
  fi
  mkdir -p "$(dirname "$CHROOT")"
  exec 9>"$CHROOT.lock"
  flock 9
  if [ -f "$STAMP" ] && [ "$(cat "$STAMP")" = "$want" ]; then  # set up meanwhile by another run
    flock -u 9; setup; return 0
  fi
  t0=$SECONDS
  trixie_bootstrap "$CHROOT"
  t=$SECONDS; echo "py313: chroot ready ($((t - t0)) s)"
  trixie_mount "$CHROOT" "$REPO"
  copy_ca
  trixie_check_network "$(trixie_mirror_host)" pypi.org:443 files.pythonhosted.org:443
  echo "py313: apt-get install (${#APT_PACKAGES[@]} packages)"
  in_chroot --cwd / "export DEBIAN_FRONTEND=noninteractive; apt-get update -q >/tmp/apt.log 2>&1 &&
    apt-get install -y -q --no-install-recommends ${APT_PACKAGES[*]} >>/tmp/apt.log 2>&1 && apt-get clean" || {
      tail -15 "$CHROOT/tmp/apt.log" >&2; trixie_die "apt-get install failed in the chroot (log: $CHROOT/tmp/apt.log)"; }
  echo "py313: apt done ($((SECONDS - t)) s)"; t=$SECONDS
  echo "py313: venv $VENV + pip install -r $LOCK (--no-deps)"
  # /etc/mtab: Blender lists mounted file systems from it (minbase has none).
  in_chroot --cwd / "[ -e /etc/mtab ] || ln -s ../proc/self/mounts /etc/mtab
    [ -x $VENV/bin/python ] || python3 -m venv --system-site-packages $VENV"
  in_chroot "python -m pip install -q --no-deps -r $LOCK" ||
    trixie_die "pip install -r $LOCK failed in the chroot (see above)"
  # Every requirement of the locked packages met; what pip check says about Debian's own
  # packages (python3-torch 2.6 asks for sympy==1.13.1 beside Debian's 1.13.3) is only shown.
  local names problems
  names=$(sed -n 's/^\([A-Za-z0-9_.-]*\)==.*/\1/p' "$REPO/$LOCK" | tr 'A-Z_.' 'a-z--' | paste -sd'|')
  problems=$(in_chroot "python -m pip check" || true)
  if grep -qiE "^($names) " <<<"$problems"; then
    grep -iE "^($names) " <<<"$problems" >&2
    trixie_die "a requirement of $LOCK is not met (add it to $LOCK or to APT_PACKAGES)"
  fi
  grep -v "^No broken requirements" <<<"$problems" | sed 's/^/py313: note (Debian package metadata): /' || true
  editable
  # What the tests import, from where.
  in_chroot "python -c 'import sys, numpy, torch, bpy, cv2, OpenImageIO, scipy, safetensors, smplx, idol_core
print(\"py313: Python\", sys.version.split()[0], \"numpy\", numpy.__version__, \"torch\", torch.__version__,
      \"bpy\", bpy.app.version_string, \"OpenImageIO\", OpenImageIO.VERSION_STRING)'" ||
    trixie_die "the py313 environment does not import (see above)"
  echo "py313: pip done ($((SECONDS - t)) s); setup $((SECONDS - t0)) s"
  echo "$want" > "$STAMP"
  flock -u 9
}

case "$cmd" in
  setup) setup ;;
  shell) setup; in_chroot 'exec bash -i' ;;
  run)
    [ $# -gt 0 ] || trixie_die "run needs a command"
    setup; in_chroot "$(printf '%q ' "$@")" ;;
  test)
    setup
    if [ $# -gt 0 ]; then
      in_chroot "python -m pytest -p no:cacheprovider $(printf '%q ' "$@")"
      exit $?
    fi
    rc=0
    in_chroot "python -m pytest -p no:cacheprovider tests" || rc=1
    in_chroot "python -m pytest -p no:cacheprovider addon_tests" || rc=1
    [ $rc = 0 ] || echo "py313: test FAILED (Python 3.13 / bpy 5.2 line; see the pytest summaries above)" >&2
    exit $rc ;;
esac
