#!/usr/bin/env bash
# Interoperability check with the independent Python tus client `tuspy`: installs it into a
# virtualenv under the cargo target directory and runs the ignored `interop` test against it.
# Needs python3 with venv and network access to PyPI for the install.
set -euo pipefail
cd "$(dirname "$0")/.."
target="${CARGO_TARGET_DIR:-target}"
venv="$target/tuspy-venv"
if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
fi
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check tuspy
ORCHESIS_TEST_PYTHON="$(cd "$venv/bin" && pwd)/python" \
    cargo test --test api interop -- --ignored --nocapture
