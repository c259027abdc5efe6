#!/usr/bin/env bash
# rigidseg developer entry point. Does all set-up on a fresh Debian/Ubuntu machine
# (Debian packages, a virtual environment in .venv, the package built and installed),
# and is quick when that is already done.
#
#   bash dev.sh demo    set up, then run the built-in example
#   bash dev.sh test    set up (with chromium for the viewer test), then run every test
#                       (C++ under ctest, the import layers with lint-imports, Python with pytest)
#   bash dev.sh build   set up only
#   bash dev.sh blender set up, then Blender as a module (bpy, with rigidseg) in .venv-blender
#                       (Alembic/FBX input, Alembic output, the add-on's test); `test` does it too
#   bash dev.sh bench   set up (with the bench extra), then run the benchmarks in bench/
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
cd "$ROOT"
VENV="$ROOT/.venv"
PY="$VENV/bin/python"
BLENDER_VENV="$ROOT/.venv-blender"   # bpy pins Python 3.11 and numpy<2: an environment of its own
export CMAKE_BUILD_PARALLEL_LEVEL="${CMAKE_BUILD_PARALLEL_LEVEL:-2}"

APT_PACKAGES=(g++ libeigen3-dev libflann-dev libopenmesh-dev libspectra-dev liblz4-dev catch2)

say() { printf '[dev.sh] %s\n' "$*" >&2; }

as_root() {
  if [ "$(id -u)" -eq 0 ]; then "$@"; else sudo "$@"; fi
}

ensure_apt() {
  local missing=()
  for p in "${APT_PACKAGES[@]}" "$@"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
  done
  if [ "${#missing[@]}" -gt 0 ]; then
    say "installing Debian packages: ${missing[*]}"
    as_root apt-get update -qq
    DEBIAN_FRONTEND=noninteractive as_root apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
  fi
}

ensure_venv() {
  if [ ! -x "$PY" ]; then
    say "creating the virtual environment .venv"
    if ! python3 -m venv "$VENV" 2>/dev/null; then
      rm -rf "$VENV"
      ensure_apt python3-venv python3-dev
      python3 -m venv "$VENV"
    fi
  fi
  if ! "$PY" -c 'import sysconfig, os, sys; sys.exit(not os.path.exists(os.path.join(sysconfig.get_paths()["include"], "Python.h")))'; then
    ensure_apt python3-dev
  fi
}

# pip packages the build and the tests need; re-installed when pyproject.toml changes.
ensure_pip() {
  local extras="$1" stamp="$VENV/.pip-$1" want
  want="$(sha1sum pyproject.toml | cut -c1-40)"
  if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
    say "installing Python build and $extras dependencies"
    "$PY" -m pip install -q --upgrade pip >/dev/null
    "$PY" -m pip install -q "scikit-build-core>=0.10" "pybind11>=2.12" cmake ninja
    "$PY" - "$extras" <<'PYEOF' > "$VENV/.requirements"
import sys, tomllib
project = tomllib.load(open("pyproject.toml", "rb"))["project"]
reqs = list(project["dependencies"])
for extra in sys.argv[1].split(","):
    reqs += project.get("optional-dependencies", {}).get(extra, [])
print("\n".join(reqs))
PYEOF
    "$PY" -m pip install -q -r "$VENV/.requirements"
    echo "$want" > "$stamp"
  fi
}

# Build the package's wheel and install it (non-editable, so tests run against what users
# get); skipped when no source file changed since the last install.
ensure_build() {
  local stamp="$VENV/.build-stamp" want
  want="$(find CMakeLists.txt pyproject.toml cpp python -type f \( -name '*.cpp' -o -name '*.hpp' -o -name '*.py' \
          -o -name '*.txt' -o -name '*.toml' -o -name '*.in' -o -name '*.typed' -o -name '*.js' -o -name '*.html' \) \
          -print0 | sort -z | xargs -0 sha1sum | sha1sum | cut -c1-40)"
  if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ] || ! "$PY" -c 'import rigidseg._core' 2>/dev/null \
      || ! ls build/dist/rigidseg-*.whl >/dev/null 2>&1; then
    say "building and installing rigidseg"
    rm -rf build/dist
    PATH="$VENV/bin:$PATH" "$PY" -m pip wheel -q --no-build-isolation --no-deps \
      -Cbuild-dir=build/wheel -w build/dist "$ROOT"
    "$PY" -m pip install -q --no-deps --force-reinstall build/dist/rigidseg-*.whl
    echo "$want" > "$stamp"
  fi
}

# Blender as a Python module with the same wheel (its _core does not depend on numpy's
# version), re-installed when the wheel changes.
ensure_blender() {
  local stamp="$BLENDER_VENV/.wheel-stamp" want py=""
  for candidate in python3.11 python3; do
    if command -v "$candidate" >/dev/null && [ "$("$candidate" -c 'import sys; print(sys.version_info[:2] == (3, 11))')" = True ]; then
      py="$candidate"; break
    fi
  done
  if [ -z "$py" ]; then
    say "no Python 3.11 (bpy 5.0 needs it): skipping .venv-blender; the Alembic/FBX/add-on tests skip"
    return 0
  fi
  want="$(sha1sum build/dist/rigidseg-*.whl | cut -c1-40)"
  if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ] || [ ! -x "$BLENDER_VENV/bin/python" ]; then
    say "setting up Blender as a module (bpy) in .venv-blender"
    [ -x "$BLENDER_VENV/bin/python" ] || "$py" -m venv "$BLENDER_VENV"
    "$BLENDER_VENV/bin/python" -m pip install -q --upgrade pip >/dev/null
    "$BLENDER_VENV/bin/python" - <<'PYEOF' > "$BLENDER_VENV/.requirements"
import tomllib
print("\n".join(tomllib.load(open("pyproject.toml", "rb"))["project"]["optional-dependencies"]["blender"]))
PYEOF
    "$BLENDER_VENV/bin/python" -m pip install -q -r "$BLENDER_VENV/.requirements"
    "$BLENDER_VENV/bin/python" -m pip install -q --force-reinstall --no-deps build/dist/rigidseg-*.whl
    "$BLENDER_VENV/bin/python" -m pip install -q build/dist/rigidseg-*.whl   # its dependencies
    echo "$want" > "$stamp"
  fi
  export RIGIDSEG_BLENDER="$BLENDER_VENV/bin/python"
}

setup() {
  ensure_apt
  ensure_venv
  ensure_pip "${1:-test}"
  ensure_build
}

run_cpp_tests() {
  say "C++ tests (ctest)"
  PATH="$VENV/bin:$PATH" cmake -S "$ROOT" -B build/cpp -G Ninja -DCMAKE_BUILD_TYPE=Release >/dev/null
  PATH="$VENV/bin:$PATH" cmake --build build/cpp
  PATH="$VENV/bin:$PATH" ctest --test-dir build/cpp --output-on-failure
}

run_python_tests() {
  say "import layers (lint-imports, .importlinter)"
  "$VENV/bin/lint-imports" --no-cache
  say "Python tests (pytest, against the installed package, from outside the source tree)"
  local scratch
  scratch="$(mktemp -d)"
  (cd "$scratch" && "$PY" -m pytest "$ROOT/tests" -p no:cacheprovider -rs "$@")
  rm -rf "$scratch"
}

case "${1:-}" in
  demo) setup test; shift; "$VENV/bin/rigidseg" demo "$@" ;;
  test) APT_PACKAGES+=(chromium); setup test; ensure_blender; shift; run_cpp_tests; run_python_tests "$@" ;;
  build) setup test ;;
  blender) setup test; ensure_blender ;;
  bench) setup test,bench; shift; "$PY" "$ROOT/bench/run_all.py" "$@" ;;
  *) echo "usage: bash dev.sh demo|test|build|blender|bench" >&2; exit 2 ;;
esac
