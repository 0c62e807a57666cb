#!/usr/bin/env bash
# Fetches what the MuJoCo pick-and-place world (crates/rail-mujoco, feature `mujoco`) needs, from
# the Python package index only (pip download --no-deps), into the git-ignored folder .deps/:
#
#   .deps/mujoco/lib/libmujoco.so.3.17.0 (+ libmujoco.so link)  from the wheel mujoco==3.17.0
#   .deps/robosuite/...                                         from the wheel robosuite==1.5.2
#       the Panda arm MJCF (robots/panda/robot.xml) and its collision meshes (link0..7.stl),
#       the Panda gripper MJCF and its collision meshes (hand.stl, finger.stl), the Rethink
#       minimal mount and its collision mesh, the bins arena MJCF. No visual meshes, no textures.
#
# Nothing is committed and nothing comes from any other host. Idempotent: once done it checks the
# files and exits in well under a second. Then:
#
#   MUJOCO_DYNAMIC_LINK_DIR="$PWD/.deps/mujoco/lib" cargo test --release -p rail-mujoco --features mujoco
#
# (the crate's build script bakes the library folder into the test binaries' rpath, so no
# LD_LIBRARY_PATH is needed). Needs python3 with pip, and unzip or python3's zipfile.
set -euo pipefail

MUJOCO_VERSION=3.17.0
ROBOSUITE_VERSION=1.5.2

ROOT="$(cd "$(dirname "$0")/.." && pwd)"
DEPS="$ROOT/.deps"
LIB_DIR="$DEPS/mujoco/lib"
RS_DIR="$DEPS/robosuite"
STAMP_MJ="$DEPS/mujoco/.done-$MUJOCO_VERSION"
STAMP_RS="$RS_DIR/.done-$ROBOSUITE_VERSION"

die() { echo "setup-mujoco: error: $*" >&2; exit 1; }
say() { echo "setup-mujoco: $*" >&2; }

# The files the scene needs from robosuite, relative to robosuite/models/assets/ in the wheel.
RS_FILES=(
  robots/panda/robot.xml
  robots/panda/meshes/link0.stl
  robots/panda/meshes/link1.stl
  robots/panda/meshes/link2.stl
  robots/panda/meshes/link3.stl
  robots/panda/meshes/link4.stl
  robots/panda/meshes/link5.stl
  robots/panda/meshes/link6.stl
  robots/panda/meshes/link7.stl
  grippers/panda_gripper.xml
  grippers/meshes/panda_gripper/hand.stl
  grippers/meshes/panda_gripper/finger.stl
  bases/rethink_minimal_mount.xml
  bases/meshes/rethink_minimal_mount/pedestal_collision.stl
  arenas/bins_arena.xml
)

all_present() {
  [[ -f "$STAMP_MJ" && -f "$LIB_DIR/libmujoco.so.$MUJOCO_VERSION" && -L "$LIB_DIR/libmujoco.so" ]] || return 1
  [[ -f "$STAMP_RS" ]] || return 1
  local f
  for f in "${RS_FILES[@]}"; do [[ -s "$RS_DIR/$f" ]] || return 1; done
  return 0
}

if all_present; then
  say "already set up in $DEPS (MuJoCo $MUJOCO_VERSION, robosuite $ROBOSUITE_VERSION assets)"
  echo "$LIB_DIR"
  exit 0
fi

case "$(uname -s)-$(uname -m)" in
  Linux-x86_64|Linux-aarch64) ;;
  *) die "the MuJoCo wheel's libmujoco.so is for Linux (x86_64, aarch64); this is $(uname -s)-$(uname -m)" ;;
esac
command -v python3 >/dev/null || die "python3 not found (needed for 'python3 -m pip download')"
python3 -m pip --version >/dev/null 2>&1 || die "pip not found for python3 (install python3-pip)"

WORK="$(mktemp -d)"
trap 'rm -rf "$WORK"' EXIT

# Extract members of a wheel (a zip) with Python's zipfile: no unzip needed.
unzip_members() { # wheel dest member...
  local wheel="$1" dest="$2"; shift 2
  python3 - "$wheel" "$dest" "$@" <<'PY' || exit 1
import sys, zipfile, os
wheel, dest, members = sys.argv[1], sys.argv[2], sys.argv[3:]
with zipfile.ZipFile(wheel) as z:
    names = set(z.namelist())
    for m in members:
        if m not in names:
            sys.exit(f"setup-mujoco: error: {os.path.basename(wheel)} has no member {m}")
        z.extract(m, dest)
PY
}

if [[ ! -f "$STAMP_MJ" || ! -f "$LIB_DIR/libmujoco.so.$MUJOCO_VERSION" ]]; then
  say "downloading the mujoco==$MUJOCO_VERSION wheel from the package index"
  python3 -m pip download --quiet --no-deps --only-binary=:all: -d "$WORK/mj" "mujoco==$MUJOCO_VERSION" \
    || die "pip could not download mujoco==$MUJOCO_VERSION from the package index (network? index URL?)"
  WHEEL="$(ls "$WORK"/mj/mujoco-"$MUJOCO_VERSION"-*.whl 2>/dev/null | head -1)"
  [[ -n "$WHEEL" ]] || die "pip did not produce a mujoco-$MUJOCO_VERSION wheel in $WORK/mj"
  unzip_members "$WHEEL" "$WORK/mj/x" "mujoco/libmujoco.so.$MUJOCO_VERSION" "mujoco-$MUJOCO_VERSION.dist-info/licenses/LICENSE"
  mkdir -p "$LIB_DIR"
  install -m 0755 "$WORK/mj/x/mujoco/libmujoco.so.$MUJOCO_VERSION" "$LIB_DIR/"
  cp "$WORK/mj/x/mujoco-$MUJOCO_VERSION.dist-info/licenses/LICENSE" "$DEPS/mujoco/LICENSE"
  touch "$STAMP_MJ"
fi
# The linker looks for libmujoco.so; the library's SONAME is libmujoco.so.$MUJOCO_VERSION.
ln -sfn "libmujoco.so.$MUJOCO_VERSION" "$LIB_DIR/libmujoco.so"

missing=0
for f in "${RS_FILES[@]}"; do [[ -s "$RS_DIR/$f" ]] || missing=1; done
if [[ ! -f "$STAMP_RS" || $missing -eq 1 ]]; then
  say "downloading the robosuite==$ROBOSUITE_VERSION wheel (about 160 MB) from the package index"
  python3 -m pip download --quiet --no-deps --only-binary=:all: -d "$WORK/rs" "robosuite==$ROBOSUITE_VERSION" \
    || die "pip could not download robosuite==$ROBOSUITE_VERSION from the package index (network? index URL?)"
  WHEEL="$(ls "$WORK"/rs/robosuite-"$ROBOSUITE_VERSION"-*.whl 2>/dev/null | head -1)"
  [[ -n "$WHEEL" ]] || die "pip did not produce a robosuite-$ROBOSUITE_VERSION wheel in $WORK/rs"
  members=()
  for f in "${RS_FILES[@]}"; do members+=("robosuite/models/assets/$f"); done
  members+=("robosuite-$ROBOSUITE_VERSION.dist-info/licenses/LICENSE")
  unzip_members "$WHEEL" "$WORK/rs/x" "${members[@]}"
  rm -rf "$RS_DIR"
  mkdir -p "$RS_DIR"
  cp -r "$WORK/rs/x/robosuite/models/assets/." "$RS_DIR/"
  cp "$WORK/rs/x/robosuite-$ROBOSUITE_VERSION.dist-info/licenses/LICENSE" "$RS_DIR/LICENSE"
  touch "$STAMP_RS"
fi

all_present || die "setup finished but files are missing under $DEPS (remove it and rerun)"
say "done: MuJoCo $MUJOCO_VERSION in $LIB_DIR, robosuite $ROBOSUITE_VERSION assets in $RS_DIR ($(du -sh "$RS_DIR" | cut -f1))"
echo "$LIB_DIR"
