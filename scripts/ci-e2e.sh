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

cd e2e
start=$(date +%s)
npm test
echo "e2e: passed in $(( $(date +%s) - start )) s; screenshots in $root/target/e2e-screenshots/"
