#!/usr/bin/env bash
# Regenerates the figures the README shows, from the paper scenario and the current code:
# bash docs/figures/regenerate.sh
set -euo pipefail
cd "$(dirname "$0")/../.."
out=$(mktemp -d)
cargo run --release -- run --out "$out" --quiet
cp "$out/trajectory.png" "$out/inputs.png" docs/figures/
rm -rf "$out"
