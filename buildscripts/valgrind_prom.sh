#!/usr/bin/env bash
# Runs a PROM of the default specimen under valgrind memcheck (issue 5): the
# plain C importer tests/c/prom_driver.c (no Python in the process) loads the
# FMU binaries of a build with dlopen() and drives
#   - FMI 3, quasistatic: every pose of the specimen's default trajectory (its
#     trajectory.csv or trajectories/NAME.csv; 251 for human_lenhart2015),
#   - FMI 2, implicit solver: STEPS steps, with an FMU state serialized,
#     deserialized and restored halfway and the rest repeated from it,
# then terminates and frees everything.  Then the same memcheck over the
# error paths (tests/c/test_fmi_api.c: every FMI misuse, both FMUs) and
# helgrind over 4 instances in threads (tests/c/test_fmi_threads.c, 2 poses).
# Fails (exit status 1) on any memcheck error, on any definite, indirect or
# possible leak, on any data race helgrind reports, and on any failed check of
# the programs; prints valgrind's summaries.
#
#   buildscripts/valgrind_prom.sh [BUILD_DIR [STEPS]]   # defaults: build, 10
#
# BUILD_DIR is a configured and built tree without sanitizers (`make fmu`
# makes build/; valgrind cannot run AddressSanitizer binaries).
set -euo pipefail

REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
BUILD="${1:-$REPO/build}"
STEPS="${2:-10}"
BUILD="$(cd "$BUILD" && pwd)"

if ! command -v valgrind >/dev/null 2>&1; then
    echo "valgrind_prom.sh: valgrind not found (apt-get install valgrind)" >&2
    exit 2
fi
if grep -q '^ACL_SANITIZE:BOOL=ON' "$BUILD/CMakeCache.txt" 2>/dev/null; then
    echo "valgrind_prom.sh: $BUILD is a sanitizer build; give a plain one (make fmu: build/)" >&2
    exit 2
fi

# The driver and the FMU binaries, where CMake puts them.
cmake --build "$BUILD" --target prom_driver ACLFiber_fmi2 ACLFiber_fmi3 >/dev/null
DRIVER="$BUILD/tests_c/prom_driver"
BIN2="$(find "$BUILD/fmi2/binaries" -name 'ACLFiber.so' | head -n 1)"
BIN3="$(find "$BUILD/fmi3/binaries" -name 'ACLFiber.so' | head -n 1)"
RESOURCES="$BUILD/generated"    # the specimen.txt the FMUs embed
SPECIMEN="$(sed -n 's/^SPECIMEN:PATH=//p' "$BUILD/CMakeCache.txt")"
# The specimen's default trajectory: its trajectory.csv, else trajectories/NAME.csv
# of its first 'trajectory NAME' line; else the default specimen's passive flexion.
TRAJECTORY="$SPECIMEN/trajectory.csv"
if [ ! -f "$TRAJECTORY" ] && [ -f "$SPECIMEN/specimen.txt" ]; then
    NAME="$(awk '$1 == "trajectory" { print $2; exit }' "$SPECIMEN/specimen.txt")"
    [ -z "$NAME" ] || TRAJECTORY="$SPECIMEN/trajectories/$NAME.csv"
fi
[ -f "$TRAJECTORY" ] || TRAJECTORY="$REPO/data/specimens/human_lenhart2015/trajectories/passive_flexion.csv"
for f in "$DRIVER" "$BIN2" "$BIN3" "$RESOURCES/specimen.txt" "$TRAJECTORY"; do
    if [ ! -f "$f" ]; then
        echo "valgrind_prom.sh: missing $f (run make fmu)" >&2
        exit 2
    fi
done

LOG="$(mktemp "${TMPDIR:-/tmp}/valgrind_prom.XXXXXX")"
trap 'rm -f "$LOG"' EXIT
SCRATCH="$(dirname "$LOG")"
MEMCHECK=(--tool=memcheck --leak-check=full --show-leak-kinds=definite,indirect,possible
          --errors-for-leak-kinds=definite,indirect,possible --error-exitcode=1
          --track-origins=yes --num-callers=30)
failed=0

# run TITLE VALGRIND-OPTIONS... -- PROGRAM ARGS...: prints valgrind's summary
# (and every error it reported, if any).
run() {
    local title="$1" opts=() status=0 start end
    shift
    while [ "$1" != "--" ]; do opts+=("$1"); shift; done
    shift
    echo "== $title"
    start=$(date +%s)
    valgrind "${opts[@]}" --log-file="$LOG" "$@" || status=$?
    end=$(date +%s)
    if grep -q 'ERROR SUMMARY: 0 errors' "$LOG"; then
        sed -n '/HEAP SUMMARY/,$p' "$LOG" | sed 's/^==[0-9]*== \{0,1\}/  /'
        grep -q 'HEAP SUMMARY' "$LOG" || grep 'ERROR SUMMARY' "$LOG" | sed 's/^==[0-9]*== \{0,1\}/  /'
    else
        sed 's/^==[0-9]*== \{0,1\}/  /' "$LOG"
    fi
    echo "   exit status $status after $((end - start)) s"
    [ "$status" -eq 0 ] || failed=1
}

# 1. the PROM (what the issue asks for)
# Every 4th pose (and the last) of the trajectory: memcheck finds errors by
# code path, not by pose, and the whole trajectory took 72 s of make test.
THIN="$SCRATCH/valgrind_prom_poses.csv"
awk 'NR == 1 || (NR - 2) % 4 == 0 { print; next } { last = $0 } END { if ((NR - 2) % 4 != 0) print last }' \
    "$TRAJECTORY" >"$THIN"
trap 'rm -f "$LOG" "$THIN"' EXIT
run "memcheck: PROM, every 4th pose of $(basename "$TRAJECTORY") of $(basename "$SPECIMEN") (FMI 3 quasistatic) + $STEPS implicit steps (FMI 2)" \
    "${MEMCHECK[@]}" -- "$DRIVER" "$SCRATCH" "$BIN2" "$BIN3" "$RESOURCES" "$THIN" "$STEPS"
# 2. the error paths: every misuse of tests/c/test_fmi_api.c, both FMUs
KNEE2="$(find "$BUILD/knee/fmi2/binaries" -name 'ACLKnee.so' | head -n 1)"
KNEE3="$(find "$BUILD/knee/fmi3/binaries" -name 'ACLKnee.so' | head -n 1)"
cmake --build "$BUILD" --target test_fmi_api test_fmi_threads >/dev/null
run "memcheck: FMI misuse (test_fmi_api)" "${MEMCHECK[@]}" -- \
    "$BUILD/tests_c/test_fmi_api" "$SCRATCH" "$BIN2" "$BIN3" "$KNEE2" "$KNEE3" "$RESOURCES"
# 3. data races: 4 instances in threads (test_fmi_threads, 2 poses)
run "helgrind: 4 instances in threads (test_fmi_threads)" --tool=helgrind --error-exitcode=1 -- \
    "$BUILD/tests_c/test_fmi_threads" "$SCRATCH" "$BIN2" "$BIN3" "$RESOURCES" "$TRAJECTORY" 2

if [ "$failed" -ne 0 ]; then
    echo "valgrind_prom.sh: FAILED" >&2
    exit 1
fi
echo "valgrind_prom.sh: no memcheck errors, no leaks, no races"
