#!/usr/bin/env bash
# Sourced by demo.sh and test.sh: installs what a fresh machine lacks, once.
# ensure_node: npm packages (npm ci from the lock). ensure_venv: .venv with the python package.
# ensure_apt PKG...: Debian packages (chromium for Playwright, blender for the BVH import test).
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"

ensure_node() {
  command -v npm >/dev/null || { echo "setup: npm is missing: install Node.js 20+ first" >&2; return 1; }
  local stamp="$ROOT/node_modules/.attt2m-lock"
  local want; want=$(sha256sum "$ROOT/package-lock.json" 2>/dev/null | cut -d' ' -f1)
  if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
    echo "setup: installing npm packages" >&2
    (cd "$ROOT" && if [ -f package-lock.json ]; then npm ci --no-audit --no-fund; else npm install --no-audit --no-fund; fi) || return 1
    sha256sum "$ROOT/package-lock.json" | cut -d' ' -f1 > "$stamp"
  fi
}

ensure_venv() {
  local py="$ROOT/.venv/bin/python" stamp="$ROOT/.venv/.attt2m-pyproject"
  local want; want=$(cat "$ROOT/python/pyproject.toml" "$ROOT/python/constraints.txt" | sha256sum | cut -d' ' -f1)
  if [ ! -x "$py" ]; then
    echo "setup: creating the Python venv in .venv (torch is ~3 GB the first time)" >&2
    python3 -m venv "$ROOT/.venv" || return 1
  fi
  if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
    echo "setup: installing the attt2m package into .venv" >&2
    "$py" -m pip install -q --upgrade pip && "$py" -m pip install -q -c "$ROOT/python/constraints.txt" -e "$ROOT/python[test]" || return 1
    echo "$want" > "$stamp"
  fi
}

ensure_apt() {
  local missing=()
  for pkg in "$@"; do dpkg -s "$pkg" >/dev/null 2>&1 || missing+=("$pkg"); done
  [ ${#missing[@]} -eq 0 ] && return 0
  echo "setup: installing Debian packages: ${missing[*]}" >&2
  local sudo=""; [ "$(id -u)" -eq 0 ] || sudo="sudo"
  $sudo apt-get update -q && DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -q "${missing[@]}"
}
