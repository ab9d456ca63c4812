#!/usr/bin/env bash
# What a GPU machine's run copies is the checkout's tracked and untracked-not-ignored files, at most
# 64 MiB; weights/ and public/models/ alone are over 100 MB and the chain there needs neither
# (docs/device.md). `hide` takes them out of git's index (the files stay on disk) and ignores them,
# `restore` puts the index back. Commit nothing between the two: a commit then would delete them.
#
#   bash scripts/device_tree.sh hide      # before the device tool's run
#   bash scripts/device_tree.sh restore   # right after it (safe to run twice)
#   bash scripts/device_tree.sh size      # the bytes that would travel, .device included
set -euo pipefail
cd "$(dirname "$0")/.."
PATHS=(weights public/models)
exclude=$(git rev-parse --git-path info/exclude)
mkdir -p "$(dirname "$exclude")"
touch "$exclude"
case "${1:-}" in
  hide)
    git rm -r -q --cached "${PATHS[@]}"
    for p in "${PATHS[@]}"; do grep -qxF "/$p/" "$exclude" || echo "/$p/" >> "$exclude"; done
    ;;
  restore)
    for p in "${PATHS[@]}"; do sed -i "\#^/$p/\$#d" "$exclude"; done
    git reset -q -- "${PATHS[@]}"
    ;;
  size)
    { git ls-files -z --cached --others --exclude-standard; find .device -type f -print0 2>/dev/null; } |
      xargs -0 du -cb 2>/dev/null | tail -1 | awk '{printf "%.1f MiB would travel (the limit is 64)\n", $1 / 2^20}'
    ;;
  *)
    echo "usage: bash scripts/device_tree.sh hide | restore | size" >&2
    exit 2
    ;;
esac
