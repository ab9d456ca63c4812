#!/usr/bin/env bash
# Every test suite: pytest (python/, export/), Vitest (web/), Playwright (e2e/, production build).
# Installs what a fresh machine lacks first (see setup.sh).
set -euo pipefail
source "$(dirname "$0")/setup.sh"
cd "$ROOT"
ensure_apt chromium blender
ensure_venv
ensure_node
export HF_HUB_OFFLINE=1 TRANSFORMERS_OFFLINE=1
echo "== pytest" >&2
.venv/bin/python -m pytest -q python/tests
if ls web/test/*.test.ts >/dev/null 2>&1; then
  echo "== vitest" >&2
  npx vitest run --config web/vite.config.ts
fi
if ls e2e/*.spec.ts >/dev/null 2>&1; then
  echo "== playwright" >&2
  npx playwright test --config e2e/playwright.config.ts
fi
