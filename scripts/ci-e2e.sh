#!/bin/sh
# End-to-end tests of the browser front end: Debian's Chromium (installed if missing), driven by
# playwright-core from e2e/ (npm ci), against a real `orchesis serve` on port 0. Screenshots land
# in target/e2e-screenshots/. Exits non-zero on any failure.
set -eu
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"

if [ ! -x /usr/bin/chromium ]; then
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -q
    apt-get install -y -q --no-install-recommends chromium
fi

(cd e2e && npm ci --no-audit --no-fund)

# The vendored libraries must be exactly what the lock file pins.
sh scripts/vendor-web.sh >/dev/null
if ! git diff --quiet -- static/vendor; then
    echo "static/vendor differs from e2e/package-lock.json: run scripts/vendor-web.sh and commit" >&2
    git diff --stat -- static/vendor >&2
    exit 1
fi

cargo build --bin orchesis
target=${CARGO_TARGET_DIR:-$root/target}
export ORCHESIS_BIN="$target/debug/orchesis"
# The issue's budget (take page interactive in under 1 s) is for the server as the README runs it,
# the release build: measured there at 618-777 ms (median 658 ms) on 2026-12-15. CI drives the
# debug build, which decodes the 7,200 asset rows and the motion JSON more slowly (880-1,040 ms
# measured on the same machine), so CI's gate is a regression bound with room for that.
export ORCHESIS_E2E_INTERACTIVE_MS="${ORCHESIS_E2E_INTERACTIVE_MS:-1500}"

cd e2e
start=$(date +%s)
npm test
echo "e2e: passed in $(( $(date +%s) - start )) s; screenshots in $root/target/e2e-screenshots/"
