#!/usr/bin/env bash
# Installs what genflow needs at build and run time, into a git-ignored `.deps/`
# folder of the checkout: MuJoCo's shared library (from the mujoco==3.17.0 wheel),
# Meta-World's scene assets (from the metaworld==3.1.1 wheel), and Mesa's EGL
# (Debian packages) for offscreen rendering. Idempotent: a second run only checks.
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
deps="$root/.deps"
# Downloaded wheels are kept outside the checkout, so fresh clones reuse them.
wheels="${GENFLOW_CACHE:-$HOME/.cache/genflow}/wheels"

# One exact wheel each, so that the checksums hold on every machine.
MUJOCO_WHEEL="mujoco-3.17.0-cp311-cp311-manylinux_2_27_x86_64.manylinux_2_28_x86_64.whl"
MUJOCO_SHA256="d66928d86a2d1b601bbaa4dc11db50214d17d5301bb8afd84721313b67ff0874"
METAWORLD_WHEEL="metaworld-3.1.1-py3-none-any.whl"
METAWORLD_SHA256="99e25d9baf97f2f1a19ca89c0d2ca9c6a2b396d9a9be81729de64eedc683f0d3"

say() { printf 'setup: %s\n' "$*" >&2; }

# --- Mesa EGL (offscreen OpenGL without a display) -------------------------------
egl_packages=(libegl1 libegl-mesa0 libgl1-mesa-dri)
missing=()
for p in "${egl_packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
  if [[ $(id -u) -eq 0 ]]; then
    say "installing ${missing[*]}"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq >/dev/null
    apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
  else
    say "missing Debian packages: ${missing[*]}"
    say "run: sudo apt-get update && sudo apt-get install -y ${missing[*]}"
    exit 1
  fi
fi

# --- wheels ---------------------------------------------------------------------
fetch_wheel() { # name spec sha256 [pip platform args...]
  local name="$1" spec="$2" sha="$3"; shift 3
  local file="$wheels/$name"
  if [[ -f "$file" ]] && echo "$sha  $file" | sha256sum -c --status; then
    return 0
  fi
  mkdir -p "$wheels"
  say "downloading $spec"
  python3 -m pip download --quiet --no-deps --only-binary=:all: "$@" -d "$wheels" "$spec" >&2
  if ! echo "$sha  $file" | sha256sum -c --status; then
    say "checksum mismatch for $file (expected sha256 $sha)"
    rm -f "$file"
    exit 1
  fi
}

mujoco_lib="$deps/mujoco/lib"
if [[ ! -f "$mujoco_lib/libmujoco.so.3.17.0" || ! -L "$mujoco_lib/libmujoco.so" ]]; then
  fetch_wheel "$MUJOCO_WHEEL" mujoco==3.17.0 "$MUJOCO_SHA256" \
    --python-version 3.11 --implementation cp --abi cp311 --platform manylinux_2_28_x86_64
  tmp="$(mktemp -d)"; trap 'rm -rf "$tmp"' EXIT
  python3 -m zipfile -e "$wheels/$MUJOCO_WHEEL" "$tmp" >/dev/null
  mkdir -p "$mujoco_lib.tmp"
  cp "$tmp/mujoco/libmujoco.so.3.17.0" "$mujoco_lib.tmp/"
  ln -sf libmujoco.so.3.17.0 "$mujoco_lib.tmp/libmujoco.so"
  rm -rf "$mujoco_lib"; mkdir -p "$(dirname "$mujoco_lib")"; mv "$mujoco_lib.tmp" "$mujoco_lib"
  say "MuJoCo 3.17.0 in $mujoco_lib"
fi

mw_assets="$deps/metaworld/assets"
if [[ ! -f "$mw_assets/.complete" ]]; then
  fetch_wheel "$METAWORLD_WHEEL" metaworld==3.1.1 "$METAWORLD_SHA256"
  tmp2="$(mktemp -d)"
  python3 - "$wheels/$METAWORLD_WHEEL" "$tmp2" <<'PY'
import sys, zipfile
with zipfile.ZipFile(sys.argv[1]) as z:
    for n in z.namelist():
        if n.startswith("metaworld/assets/"):
            z.extract(n, sys.argv[2])
PY
  rm -rf "$mw_assets"; mkdir -p "$(dirname "$mw_assets")"
  mv "$tmp2/metaworld/assets" "$mw_assets"; rm -rf "$tmp2"
  touch "$mw_assets/.complete"
  say "Meta-World 3.1.1 assets in $mw_assets"
fi
