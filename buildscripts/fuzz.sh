#!/usr/bin/env bash
# Fuzzes the specimen parser (fmu_src/core/specimen*.c) with libFuzzer under
# AddressSanitizer, UndefinedBehaviorSanitizer and LeakSanitizer, for a
# bounded time.
#
#   buildscripts/fuzz.sh [SECONDS]        (default 60)
#
# Builds tests/fuzz/fuzz_specimen.c with clang into build-fuzz/, copies the
# seeds of tests/fuzz/corpus_specimen/ to a scratch corpus (the repository's
# corpus is never written), runs, and prints executions and coverage.  Exits
# non-zero on any crash, leak, sanitizer finding, timeout or out-of-memory; the
# input that caused it is kept as build-fuzz/crash-* (or leak-*, timeout-*,
# oom-*), reproducible with  build-fuzz/fuzz_specimen FILE.
# Environment: CLANG, the compiler (default clang); FUZZ_CORPUS=DIR fuzzes in
# DIR (created, seeded and kept, e.g. to grow a corpus over several runs)
# instead of a scratch directory that is removed.  One fuzzing process.
set -euo pipefail

repo=$(cd "$(dirname "$0")/.." && pwd)
seconds=${1:-60}
case $seconds in
    '' | *[!0-9]* | 0) echo "fuzz.sh: the time must be a positive whole number of seconds, got '$seconds'" >&2; exit 2 ;;
esac

cc=${CLANG:-clang}
if ! command -v "$cc" >/dev/null 2>&1; then
    echo "fuzz.sh: '$cc' not found: fuzzing the specimen parser needs clang with libFuzzer" >&2
    echo "         (Debian 12: apt-get install clang libclang-rt-14-dev)" >&2
    exit 2
fi

out=$repo/build-fuzz
bin=$out/fuzz_specimen
mkdir -p "$out"
# Only the parser's files and the rotation and number-text functions its checks use.
sources=("$repo/tests/fuzz/fuzz_specimen.c" "$repo"/fmu_src/core/specimen*.c "$repo/fmu_src/core/pose.c"
         "$repo/fmu_src/core/number_text.c")
cflags=(-std=c99 -g -O1 -fno-omit-frame-pointer
        -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all
        -Wall -Wextra -Wpedantic -Werror -I "$repo/fmu_src/core")
if ! "$cc" "${cflags[@]}" "${sources[@]}" -lm -o "$bin" 2>"$out/build.log"; then
    cat "$out/build.log" >&2
    if grep -qi 'libclang_rt.fuzzer\|fsanitize=fuzzer' "$out/build.log"; then
        echo "fuzz.sh: $cc cannot link libFuzzer (Debian 12: apt-get install libclang-rt-14-dev)" >&2
    fi
    echo "fuzz.sh: building the fuzzer failed" >&2
    exit 2
fi

if [ -n "${FUZZ_CORPUS:-}" ]; then
    scratch=$FUZZ_CORPUS
    mkdir -p "$scratch"
else
    scratch=$(mktemp -d "$out/corpus.XXXXXX")
    trap 'rm -rf "$scratch"' EXIT
fi
cp "$repo"/tests/fuzz/corpus_specimen/* "$scratch"/
rm -f "$out"/crash-* "$out"/leak-* "$out"/timeout-* "$out"/oom-* "$out"/slow-unit-*

log=$out/fuzz.log
echo "fuzz.sh: fuzzing the specimen parser for $seconds s ($(ls "$scratch" | wc -l) inputs to start from; log: $log)"
status=0
(cd "$out" && ASAN_OPTIONS=detect_leaks=1:allocator_may_return_null=1 \
    UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
    "$bin" -max_total_time="$seconds" -max_len=65536 -timeout=10 -rss_limit_mb=2048 \
    -dict="$repo/tests/fuzz/specimen.dict" -use_value_profile=1 -print_final_stats=1 \
    -artifact_prefix="$out/" "$scratch") >"$log" 2>&1 || status=$?

# The summary: the last status line and the final statistics.
grep -E '^#[0-9]+' "$log" | tail -n 1 || true
grep -E '^stat::(number_of_executed_units|average_exec_per_sec|peak_rss_mb)' "$log" || true
artifacts=$(ls "$out"/crash-* "$out"/leak-* "$out"/timeout-* "$out"/oom-* 2>/dev/null || true)
if [ "$status" -ne 0 ] || [ -n "$artifacts" ]; then
    grep -E 'ERROR|SUMMARY|broken promise|runtime error|==[0-9]+==' "$log" | head -n 20 >&2 || true
    echo "fuzz.sh: FAILED (exit $status); inputs: ${artifacts:-none}; full log: $log" >&2
    echo "fuzz.sh: reproduce with: $bin INPUT" >&2
    exit 1
fi
echo "fuzz.sh: no finding in $seconds s"
