#!/usr/bin/env bash
# The one set-up path of adaptive-dr, used by the README's commands and by CI.
#
#   1. checks the Python interpreter (CPython 3.11-3.13: the versions the pinned
#      ROS 2 Jazzy wheels and numpy/scipy pins exist for),
#   2. checks cmake and a C/C++ compiler (to build dr_interfaces),
#   3. creates the virtual environment (.venv),
#   4. installs requirements.txt into it (pinned),
#   5. builds src/dr_interfaces with cmake and installs it into the venv,
#   6. installs dr_controller, dr_plant_sim and dr_adaptation editable (imports
#      resolve to src/, so edits need no re-run) with their console scripts in
#      .venv/bin, and their share/ files (package.xml, ament index marker,
#      config/*.yaml) into the venv; puts dr_common (src/dr_interfaces/python, which
#      a colcon build installs with dr_interfaces) on the venv's path, editable too;
#      byte-compiles src/ (as pip does for what it installs).
#
# Idempotent: steps 4-6 are skipped when a stamp file in the venv matches the hash
# of their inputs, so a second run with nothing changed does no pip and no cmake.
#
# Environment (for tests and unusual machines):
#   DR_PYTHON        interpreter for the venv (default: python3)
#   DR_VENV          venv directory (default: <repo>/.venv)
#   DR_REQUIREMENTS  requirements file (default: <repo>/requirements.txt)
#   DR_BUILD_DIR     cmake build directory of dr_interfaces
#                    (default: <repo>/build/dr_interfaces)
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PYTHON="${DR_PYTHON:-python3}"
VENV="${DR_VENV:-$ROOT/.venv}"
REQUIREMENTS="${DR_REQUIREMENTS:-$ROOT/requirements.txt}"
BUILD_DIR="${DR_BUILD_DIR:-$ROOT/build/dr_interfaces}"
PY_PACKAGES=(dr_controller dr_plant_sim dr_adaptation)
SUPPORTED_PYTHONS="3.11 3.12 3.13"

STEP=0
NSTEPS=6
T_START=$SECONDS
T_STEP=$SECONDS

step() {
    STEP=$((STEP + 1))
    T_STEP=$SECONDS
    echo "[setup $STEP/$NSTEPS] $*"
}

done_step() {
    echo "[setup $STEP/$NSTEPS]   $* ($((SECONDS - T_STEP)) s)"
}

die() {
    echo "" >&2
    echo "setup.sh: ERROR: $1" >&2
    shift
    for line in "$@"; do
        echo "  $line" >&2
    done
    exit 1
}

hash_files() {
    # sha256 over the names and contents of the given files (sorted, missing ones skipped).
    local f
    for f in "$@"; do
        if [ -f "$f" ]; then
            printf '%s\n' "${f#"$ROOT"/}"
            sha256sum <"$f"
        fi
    done | sha256sum | cut -d' ' -f1
}

stamp_matches() {
    # stamp_matches NAME HASH: true if the stamp file NAME in the venv holds HASH.
    [ -f "$STAMP_DIR/$1" ] && [ "$(cat "$STAMP_DIR/$1")" = "$2" ]
}

write_stamp() {
    mkdir -p "$STAMP_DIR"
    printf '%s\n' "$2" >"$STAMP_DIR/$1"
}

cd "$ROOT"

# --- 1. Python -------------------------------------------------------------------
step "Python interpreter: $PYTHON"
if ! command -v "$PYTHON" >/dev/null 2>&1; then
    die "Python interpreter '$PYTHON' not found." \
        "adaptive-dr needs CPython ${SUPPORTED_PYTHONS// /, } (the ROS 2 Jazzy wheels on PyPI" \
        "and the pinned numpy/scipy exist for these; 3.11 is the tested one)." \
        "Get one, e.g. 'apt-get install python3 python3-venv' (Debian 12 ships 3.11)" \
        "or 'pyenv install 3.11', then run: DR_PYTHON=python3.11 bash scripts/setup.sh"
fi
PY_VERSION_OUT="$("$PYTHON" --version 2>&1 || true)"
PY_FULL="$(sed -n 's/^Python \([0-9][0-9.]*\).*/\1/p' <<<"$PY_VERSION_OUT" | head -n1)"
PY_MINOR="$(cut -d. -f1,2 <<<"$PY_FULL")"
PY_IMPL=unknown
if [[ " $SUPPORTED_PYTHONS " == *" $PY_MINOR "* ]]; then
    PY_IMPL="$("$PYTHON" -c 'import platform; print(platform.python_implementation())' 2>/dev/null || true)"
fi
if [ -z "$PY_FULL" ] || [[ " $SUPPORTED_PYTHONS " != *" $PY_MINOR "* ]] || [ "$PY_IMPL" != "CPython" ]; then
    found="${PY_VERSION_OUT:-no version}"
    [ "$PY_IMPL" != unknown ] && found="$PY_IMPL $PY_FULL"
    die "'$PYTHON' is ${found}; adaptive-dr needs CPython ${SUPPORTED_PYTHONS// /, }." \
        "The ROS 2 Jazzy wheels on PyPI (ros-jazzy-rclpy 7.1.6 and the rest) are built" \
        "per CPython version, and the pinned numpy 2.4 / scipy 1.17 need 3.11 or newer;" \
        "3.11 is the tested one." \
        "Get one, e.g. 'apt-get install python3.11 python3.11-venv' or 'pyenv install 3.11'," \
        "then run: DR_PYTHON=python3.11 bash scripts/setup.sh"
fi
if ! "$PYTHON" -c 'import venv, ensurepip' >/dev/null 2>&1; then
    die "'$PYTHON' ($PY_FULL) lacks the venv/ensurepip modules needed to create .venv." \
        "On Debian/Ubuntu: apt-get install python$PY_MINOR-venv"
fi
done_step "CPython $PY_FULL"

# --- 2. Build tools ----------------------------------------------------------------
step "Build tools for dr_interfaces: cmake and a C/C++ compiler"
if ! command -v cmake >/dev/null 2>&1; then
    die "cmake not found on PATH; it builds the message package src/dr_interfaces." \
        "Install it, e.g. 'apt-get install cmake g++' (cmake 3.22 or newer)."
fi
CMAKE_VERSION="$(cmake --version | head -n1 | awk '{print $3}')"
CC_FOUND=""
for c in "${CC:-}" cc gcc clang; do
    if [ -n "$c" ] && command -v "$c" >/dev/null 2>&1; then CC_FOUND="$c"; break; fi
done
CXX_FOUND=""
for c in "${CXX:-}" c++ g++ clang++; do
    if [ -n "$c" ] && command -v "$c" >/dev/null 2>&1; then CXX_FOUND="$c"; break; fi
done
if [ -z "$CC_FOUND" ] || [ -z "$CXX_FOUND" ]; then
    missing=""
    [ -z "$CC_FOUND" ] && missing="a C compiler (cc, gcc or clang)"
    [ -z "$CXX_FOUND" ] && missing="${missing:+$missing and }a C++ compiler (c++, g++ or clang++)"
    die "$missing not found on PATH; building src/dr_interfaces needs C and C++." \
        "Install them, e.g. 'apt-get install cmake g++' (g++ brings gcc)."
fi
done_step "cmake $CMAKE_VERSION, $CC_FOUND, $CXX_FOUND"

# --- 3. Virtual environment -----------------------------------------------------------
step "Virtual environment: $VENV"
STAMP_DIR="$VENV/.dr-setup"
VENV_PY="$VENV/bin/python"
if [ -x "$VENV_PY" ]; then
    VENV_FULL="$("$VENV_PY" -c 'import platform; print(platform.python_version())' 2>/dev/null || true)"
    if [ "$VENV_FULL" != "$PY_FULL" ]; then
        echo "[setup $STEP/$NSTEPS]   existing venv has Python '${VENV_FULL:-broken}', not $PY_FULL: recreating"
        rm -rf "$VENV"
    fi
fi
if [ -x "$VENV_PY" ]; then
    done_step "exists (Python $PY_FULL)"
else
    "$PYTHON" -m venv "$VENV" || die "could not create the venv at $VENV with '$PYTHON'." \
        "On Debian/Ubuntu: apt-get install python$PY_MINOR-venv"
    done_step "created (Python $PY_FULL)"
fi
SITE_PACKAGES="$VENV/lib/python$PY_MINOR/site-packages"
LOG_DIR="$STAMP_DIR/logs"
mkdir -p "$LOG_DIR"

# --- 4. Requirements --------------------------------------------------------------------
step "Requirements: $REQUIREMENTS"
[ -f "$REQUIREMENTS" ] || die "requirements file '$REQUIREMENTS' not found."
REQ_HASH="$(hash_files "$REQUIREMENTS")-$PY_FULL"
if stamp_matches requirements "$REQ_HASH"; then
    done_step "unchanged, skipped"
else
    echo "[setup $STEP/$NSTEPS]   pip install -r $(basename "$REQUIREMENTS") (log: $LOG_DIR/pip-requirements.log)"
    if ! "$VENV_PY" -m pip install --disable-pip-version-check -r "$REQUIREMENTS" \
        >"$LOG_DIR/pip-requirements.log" 2>&1; then
        failed="$(grep -oE '(No matching distribution found for|Could not find a version that satisfies the requirement) [^ ]+' \
            "$LOG_DIR/pip-requirements.log" | head -n1 | awk '{print $NF}' || true)"
        unreachable="$(grep -m1 -oE '(NewConnectionError|Connection refused|Temporary failure in name resolution|Name or service not known|Network is unreachable|timed out)[^)]*' \
            "$LOG_DIR/pip-requirements.log" || true)"
        if [ -n "$unreachable" ]; then
            echo "setup.sh: pip could not reach a package index: $unreachable" >&2
        fi
        if [ -n "$failed" ]; then
            die "pip could not download the requirement '$failed' (from $REQUIREMENTS)." \
                "Check the network connection and the package index pip uses" \
                "('pip config list', PIP_INDEX_URL), and that the pin exists:" \
                "'pip index versions ${failed%%[=<>!~\[]*}'." \
                "pip's output: $LOG_DIR/pip-requirements.log"
        fi
        echo "--- last lines of $LOG_DIR/pip-requirements.log:" >&2
        grep -v 'is ignored: it is neither a file nor a directory' \
            "$LOG_DIR/pip-requirements.log" | tail -n 20 >&2 || true
        die "pip install -r $REQUIREMENTS failed (see the lines above)." \
            "If it is a download error, check the network connection and the package index."
    fi
    write_stamp requirements "$REQ_HASH"
    # A new set of requirements can change what dr_interfaces is generated with.
    rm -f "$STAMP_DIR/dr_interfaces"
    done_step "installed"
fi

# --- 5. dr_interfaces ---------------------------------------------------------------------
step "dr_interfaces: cmake build in ${BUILD_DIR#"$ROOT"/}, installed into the venv"
# python/ (dr_common) is not built here: step 6 puts it on the path as it is.
mapfile -t IFACE_FILES < <(find "$ROOT/src/dr_interfaces" -path "$ROOT/src/dr_interfaces/python" -prune -o -type f -print | LC_ALL=C sort)
IFACE_HASH="$(hash_files "${IFACE_FILES[@]}")-$REQ_HASH-$VENV"
if stamp_matches dr_interfaces "$IFACE_HASH" && [ -f "$SITE_PACKAGES/dr_interfaces/__init__.py" ]; then
    done_step "unchanged, skipped"
else
    # The CMake cache records the venv it was configured against: start afresh for another.
    if [ -f "$BUILD_DIR/CMakeCache.txt" ] && ! grep -qxF "CMAKE_INSTALL_PREFIX:PATH=$VENV" "$BUILD_DIR/CMakeCache.txt"; then
        rm -rf "$BUILD_DIR"
    fi
    mkdir -p "$BUILD_DIR"
    export AMENT_PREFIX_PATH="$VENV" CMAKE_PREFIX_PATH="$VENV"
    (
        export PATH="$VENV/bin:$PATH"
        cmake -S "$ROOT/src/dr_interfaces" -B "$BUILD_DIR" \
            -DCMAKE_INSTALL_PREFIX="$VENV" \
            -DPython3_EXECUTABLE="$VENV_PY" \
            -DCMAKE_BUILD_TYPE=Release \
            -DBUILD_TESTING=OFF \
            -DDR_COMMON_INSTALL=OFF &&
            cmake --build "$BUILD_DIR" --parallel "$(nproc 2>/dev/null || echo 2)" &&
            cmake --install "$BUILD_DIR"
    ) >"$LOG_DIR/dr_interfaces.log" 2>&1 || {
        echo "--- last lines of $LOG_DIR/dr_interfaces.log:" >&2
        tail -n 30 "$LOG_DIR/dr_interfaces.log" >&2
        die "building dr_interfaces failed (full log: $LOG_DIR/dr_interfaces.log)."
    }
    write_stamp dr_interfaces "$IFACE_HASH"
    done_step "built and installed"
fi

# --- 6. Python packages ---------------------------------------------------------------------
step "Python packages: ${PY_PACKAGES[*]} (editable)"
PKG_FILES=()
for pkg in "${PY_PACKAGES[@]}"; do
    PKG_FILES+=("$ROOT/src/$pkg/setup.py" "$ROOT/src/$pkg/setup.cfg" "$ROOT/src/$pkg/package.xml")
done
mapfile -t CONFIG_FILES < <(find "$ROOT/config" -maxdepth 1 -name '*.yaml' -type f 2>/dev/null | LC_ALL=C sort)
PKG_HASH="$(hash_files "${PKG_FILES[@]}" "${CONFIG_FILES[@]}")-$REQ_HASH-$VENV"
if stamp_matches python_packages "$PKG_HASH" && [ -x "$VENV/bin/dr-simulate" ]; then
    done_step "unchanged, skipped"
else
    EDITABLE_ARGS=()
    for pkg in "${PY_PACKAGES[@]}"; do EDITABLE_ARGS+=(-e "$ROOT/src/$pkg"); done
    if ! "$VENV_PY" -m pip install --disable-pip-version-check --no-deps --no-build-isolation \
        "${EDITABLE_ARGS[@]}" >"$LOG_DIR/pip-packages.log" 2>&1; then
        grep -v 'is ignored: it is neither a file nor a directory' "$LOG_DIR/pip-packages.log" \
            | tail -n 30 >&2 || true
        die "pip install -e of ${PY_PACKAGES[*]} failed (full log: $LOG_DIR/pip-packages.log)."
    fi
    # Editable installs carry no data_files: install package.xml, the ament index
    # markers and config/*.yaml into the venv from each setup.py's own data_files.
    for pkg in "${PY_PACKAGES[@]}"; do
        (cd "$ROOT/src/$pkg" && "$VENV_PY" setup.py -q install_data --install-dir "$VENV") \
            >>"$LOG_DIR/pip-packages.log" 2>&1 ||
            die "installing the share/ files of $pkg failed (log: $LOG_DIR/pip-packages.log)."
    done
    write_stamp python_packages "$PKG_HASH"
    done_step "installed; console scripts in ${VENV#"$ROOT"/}/bin"
fi
# dr_common, editable: the venv's path names its source directory (not stamped: cheap).
DR_COMMON_PTH="$SITE_PACKAGES/dr_common.pth"
if [ "$(cat "$DR_COMMON_PTH" 2>/dev/null || true)" != "$ROOT/src/dr_interfaces/python" ]; then
    printf '%s\n' "$ROOT/src/dr_interfaces/python" >"$DR_COMMON_PTH"
    echo "[setup $STEP/$NSTEPS]   dr_common: $DR_COMMON_PTH -> src/dr_interfaces/python"
fi
# The sources' bytecode (not stamped: compileall rewrites only what changed). pip does
# not byte-compile editable installs; where PYTHONDONTWRITEBYTECODE is set, every process
# would otherwise compile each module of src/ it imports, at each start (0.05-0.1 s of CPU
# per node process of the main job: bench/bench_startup.py).
"$VENV_PY" -m compileall -q "$ROOT/src" >"$LOG_DIR/compileall.log" 2>&1 ||
    die "byte-compiling src/ failed (log: $LOG_DIR/compileall.log)."

echo "[setup] done in $((SECONDS - T_START)) s: $VENV"
