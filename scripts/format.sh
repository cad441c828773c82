#!/usr/bin/env bash
# Formats every C++ file of the tree with .clang-format.
set -euo pipefail
cd "$(dirname "$0")/.."
git ls-files '*.h' '*.cc' | xargs clang-format -i
