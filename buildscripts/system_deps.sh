#!/usr/bin/env bash
# The Debian packages a make target needs that no Python wheel provides
# (everything else comes from the package registry into .venv):
#   system_deps.sh demo   python3-venv: a venv with pip (ensurepip)
#   system_deps.sh test   also clang (the libFuzzer run, fuzz.sh), valgrind
#                         (valgrind_prom.sh, the bench's instruction count) and
#                         unzip (Ecos, a test importer, unpacks FMUs with it)
# Run as root, it installs what is missing with apt-get; otherwise it stops
# with the apt-get line to run.  gcc, cmake and make are taken as given.
set -euo pipefail
PYTHON=${PYTHON:-python3}
missing=()
"$PYTHON" -c 'import venv, ensurepip' 2>/dev/null || missing+=(python3-venv)
case "${1:-demo}" in
demo) ;;
test)
    command -v clang >/dev/null || missing+=(clang)
    command -v valgrind >/dev/null || missing+=(valgrind)
    command -v unzip >/dev/null || missing+=(unzip)
    ;;
*)
    echo "usage: $0 demo|test" >&2
    exit 2
    ;;
esac
[ ${#missing[@]} -eq 0 ] && exit 0
install=(apt-get install -y -q "${missing[@]}")
if [ "$(id -u)" -eq 0 ] && command -v apt-get >/dev/null; then
    echo "system_deps.sh: installing the Debian packages ${missing[*]}"
    apt-get update -q
    DEBIAN_FRONTEND=noninteractive "${install[@]}"
else
    echo "system_deps.sh: missing the Debian packages ${missing[*]}; as root, run:" >&2
    echo "    ${install[*]}" >&2
    exit 1
fi
