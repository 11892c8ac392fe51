#!/usr/bin/env bash
# Installs the system packages the build and the tests need, when they are missing.
# Debian (apt-get); uses sudo only when not root. Safe to run again: it does nothing when all
# packages are present.
set -euo pipefail

# package:command-or-file that shows it is installed. Nothing yet: the language and the
# checker need only the Rust toolchain. The vision drivers will add OpenCV and clang here.
needs=()

missing=()
for entry in ${needs[@]+"${needs[@]}"}; do
  package=${entry%%:*}
  probe=${entry#*:}
  if [[ "$probe" == /* ]]; then
    [[ -e "$probe" ]] || missing+=("$package")
  else
    command -v "$probe" >/dev/null 2>&1 || missing+=("$package")
  fi
done

if ((${#missing[@]} == 0)); then
  exit 0
fi

sudo=""
if [[ "$(id -u)" != 0 ]]; then
  sudo="sudo"
fi
echo "installing: ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
$sudo apt-get update -qq
$sudo apt-get install -y -qq --no-install-recommends "${missing[@]}"
