#!/usr/bin/env bash
# Builds the web app and serves it with the shipped model at http://localhost:${PORT:-4173}.
set -euo pipefail
source "$(dirname "$0")/setup.sh"
cd "$ROOT"
ensure_node
if [ ! -f web/index.html ]; then
  echo "demo: the web app (web/) does not exist yet; see README for the Python CLI" >&2
  exit 1
fi
npx vite build --config web/vite.config.ts
exec npx vite preview --config web/vite.config.ts --port "${PORT:-4173}" --strictPort
