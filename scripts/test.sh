#!/usr/bin/env bash
# Every test suite: pytest (python/tests), Vitest (web/test), Playwright (e2e/, the production build
# on its own port and folder, so it runs while `npm run demo` serves).
# Installs what a fresh machine lacks first (see setup.sh).
set -euo pipefail
source "$(dirname "$0")/setup.sh"
cd "$ROOT"
ensure_apt chromium blender
ensure_venv
ensure_node
export HF_HUB_OFFLINE=1 TRANSFORMERS_OFFLINE=1
start=$SECONDS
took() { echo "== $1 passed in $((SECONDS - start)) s (total so far)" >&2; }
echo "== pytest" >&2
# one pytest worker per core (pytest-xdist): the tests are independent, each in its own tmp folders
.venv/bin/python -m pytest -q -n auto --durations=5 python/tests
took pytest
if ls web/test/*.test.ts >/dev/null 2>&1; then
  echo "== vitest" >&2
  npx vitest run --config web/vite.config.ts
  took vitest
fi
if ls e2e/*.spec.ts >/dev/null 2>&1; then
  echo "== playwright" >&2
  npx playwright test --config e2e/playwright.config.ts
  took playwright
fi
