#!/bin/sh
# Copies the browser libraries the front end uses from e2e/node_modules (installed at the versions
# pinned in e2e/package-lock.json by `npm ci`) into static/vendor/, with their licences, so that the
# pages load nothing from outside the server. Run from anywhere: `sh scripts/vendor-web.sh`.
set -eu
root=$(cd "$(dirname "$0")/.." && pwd)
nm="$root/e2e/node_modules"
out="$root/static/vendor"
[ -d "$nm/three" ] && [ -d "$nm/tus-js-client" ] || { echo "run \`npm ci\` in e2e/ first" >&2; exit 1; }

rm -rf "$out/three" "$out/tus-js-client"
mkdir -p "$out/three/addons/controls" "$out/tus-js-client"
# three.js: the ES module build (three.module.js imports three.core.js) and OrbitControls.
cp "$nm/three/build/three.module.js" "$nm/three/build/three.core.js" "$nm/three/LICENSE" "$out/three/"
cp "$nm/three/examples/jsm/controls/OrbitControls.js" "$out/three/addons/controls/"
# tus-js-client: its browser bundle (UMD; run as a module it sets window.tus, which
# static/js/tus.js re-exports), since its ES module build imports CommonJS packages.
cp "$nm/tus-js-client/dist/tus.min.js" "$nm/tus-js-client/LICENSE" "$out/tus-js-client/"

three=$(node -p "require('$nm/three/package.json').version")
tus=$(node -p "require('$nm/tus-js-client/package.json').version")
cat > "$out/README.md" <<MD
# Vendored browser libraries

Copied from \`e2e/node_modules\` by \`scripts/vendor-web.sh\` (versions pinned in \`e2e/package-lock.json\`);
do not edit by hand. Each directory holds the library's licence.

| library | version | files | licence |
|---|---|---|---|
| three.js | $three | \`three/three.module.js\`, \`three/three.core.js\`, \`three/addons/controls/OrbitControls.js\` | MIT (\`three/LICENSE\`) |
| tus-js-client | $tus | \`tus-js-client/tus.min.js\` (browser bundle) | MIT (\`tus-js-client/LICENSE\`) |
MD
echo "vendored three $three, tus-js-client $tus into $out"
