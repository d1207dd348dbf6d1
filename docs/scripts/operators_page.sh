#!/usr/bin/env bash
# The screenshot in docs/operators.md: runs the live page's end-to-end test
# (three robots through grip-router, the page in headless Chromium), which
# saves what the browser shows once the fleet is frozen.
set -euo pipefail
cd "$(dirname "$0")/../.."
GRIP_PAGE_SCREENSHOT="$PWD/docs/img/operators_page.png" \
  cargo nextest run --workspace -E 'package(grip-tests) & binary(e2e) & test(page::the_live_page)' --no-capture
echo "wrote docs/img/operators_page.png"
