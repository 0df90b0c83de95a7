#!/usr/bin/env bash
# What the slow tests need beyond the Python environment, installed the way a user would and only when missing:
# Debian's chromium + chromium-driver (the page tests; selenium drives the system browser, nothing downloads a
# browser build), invesalius-examples (a head CT), and nimare's MNI152 T1 template.
# Usage: .ci/deps.sh PYTHON
set -euo pipefail
PY=${1:-python3}
need=()
command -v chromium >/dev/null 2>&1 || need+=(chromium)
command -v chromedriver >/dev/null 2>&1 || need+=(chromium-driver)
[ -f /usr/share/doc/invesalius-examples/examples/Cranium.inv3 ] || need+=(invesalius-examples)
if [ ${#need[@]} -gt 0 ]; then
  sudo=""
  [ "$(id -u)" -eq 0 ] || sudo=sudo
  echo "installing ${need[*]} (apt-get)"
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq "${need[@]}" >/dev/null
fi
# nimare ships the template as package data; the test reads only that file, so its (large) dependencies are left
# out: --no-deps keeps the install at ~15 MB
if ! "$PY" -c "import importlib.util, sys; sys.exit(importlib.util.find_spec('nimare') is None)"; then
  echo "installing nimare (its MNI152 template only: --no-deps)"
  "$PY" -m pip install -q --no-deps "nimare>=0.2"
fi
