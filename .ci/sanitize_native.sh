#!/usr/bin/env bash
# The native engine (cdpr_cosim/cosim/native/plan.c) and the FMUs it drives under AddressSanitizer and
# UndefinedBehaviorSanitizer, called from Python as in every run: CDPR_COSIM_EXTRA_CFLAGS adds the sanitizers to
# the flags of every library the package builds at run time (plan.c, each FMU, the census's kernels in
# cdpr_cosim/cosim/kernels; a cache of their own, fresh
# each time), the sanitizer runtime is preloaded into Python (libstdc++ too, so that ASan can intercept C++
# exceptions of the extension modules), and the tests of the native engine's loops run: the fixed-step loop,
# the macro step, ECCO's and error control's loops in C (state save, rollback, every way a run ends), events,
# extrapolation, multi-rate, FMI 3.0, branching, the elastic robot with winches and drives, the fuzzed inputs
# that reach C, the normals and census-scan kernels against NumPy. Any ASan or UBSan report or a failed test fails the script (pytest
# captures only Python's sys.stderr, so that a report on fd 2 survives a process the sanitizer ends; ASan's
# own go to files too, a test's subprocess's among them); first a deliberate overflow in a small library called
# through ctypes proves that a report is seen and fails.
# Leaks are not checked here (Python's own at exit): .ci/sanitize.sh checks the FMUs' with LeakSanitizer.
#   usage: .ci/sanitize_native.sh [PYTHON] [PYTEST ARGS...]   (default: .venv/bin/python, else python3; the
#          test files below, or the pytest arguments given)
set -euo pipefail
cd "$(dirname "$0")/.."

PYTHON="${1:-}"
if [ -z "$PYTHON" ]; then
    if [ -x .venv/bin/python ]; then PYTHON=.venv/bin/python; else PYTHON=python3; fi
fi
shift || true
CC="${CC:-cc}"
asan="$("$CC" -print-file-name=libasan.so)"
stdcxx="$("$CC" -print-file-name=libstdc++.so)"
if [ ! -e "$asan" ]; then
    echo "sanitize_native: $CC has no AddressSanitizer runtime (libasan.so)" >&2
    exit 1
fi
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
mkdir "$work/logs"

# -O1: the sanitized libraries build in half the time of -O2/-O3; every access and operation is checked alike
export CDPR_COSIM_EXTRA_CFLAGS="-O1 -g -fno-omit-frame-pointer -fsanitize=address,undefined -fno-sanitize-recover=all"
export CDPR_COSIM_CACHE="$work/cache"
export ASAN_OPTIONS="detect_leaks=0:halt_on_error=1:log_path=$work/logs/asan"
export UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1"  # reports on stderr (log_path is ASan's, preloaded)
preload="$asan"
if [ -e "$stdcxx" ]; then preload="$asan $stdcxx"; fi
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"

REPORT="runtime error:\|ERROR: AddressSanitizer\|AddressSanitizer: CHECK failed"
reports() {  # $1: a captured stderr; print ASan's report files; true if there is a report in either
    local found=1 f
    for f in "$work"/logs/*; do
        [ -e "$f" ] || continue
        cat "$f" >&2
        found=0
    done
    if grep -q "$REPORT" "$1"; then found=0; fi
    return "$found"
}

# the check itself: a signed overflow in a library called through ctypes must end the process with a report
cat > "$work/canary.c" <<'C'
int canary(int x) { return x + 1; }
C
# shellcheck disable=SC2086  # the flags are words
"$CC" -std=c99 -fPIC -shared $CDPR_COSIM_EXTRA_CFLAGS "$work/canary.c" -o "$work/canary.so"
if LD_PRELOAD="$preload" "$PYTHON" -c "import ctypes, sys; ctypes.CDLL(sys.argv[1]).canary(2**31 - 1)" \
        "$work/canary.so" 2> "$work/canary.txt" || ! grep -q "runtime error: signed integer overflow" "$work/canary.txt"; then
    echo "sanitize_native: a UBSan report in a library loaded by Python did not fail the run" >&2
    exit 1
fi
rm -f "$work"/logs/*

# the native executor must be the sanitized one (a failed build would let engine "auto" fall back to Python),
# and so must the FMUs
LD_PRELOAD="$preload" "$PYTHON" - <<'PY'
import zipfile

from cdpr_cosim.cosim import native
from cdpr_cosim.cosim.kernel_build import build_kernel
from cdpr_cosim.cosim.normals import build_library
from cdpr_cosim.fmu.build import fmu_path

path = native._build()
assert path is not None and native.native_available(), "the sanitized native executor could not be built"
with zipfile.ZipFile(fmu_path("cdpr_plant")) as z:
    plant = next(z.read(n) for n in z.namelist() if n.endswith(".so"))
kernels = [build_library(), build_kernel("census_scan")]  # the census's kernels (cosim/kernels/*.c)
assert all(k is not None for k in kernels), "a sanitized kernel could not be built"
for name, binary in ((path, path.read_bytes()), ("cdpr_plant", plant), *((k, k.read_bytes()) for k in kernels)):
    assert b"__asan_init" in binary and b"__ubsan_handle" in binary, f"{name}: not built with the sanitizers"
PY

if [ "$#" -eq 0 ]; then
    set -- tests/test_native_adaptive.py tests/test_step_control.py tests/test_events.py tests/test_cosim.py \
        tests/test_extrapolation.py tests/test_multirate.py tests/test_any_fmu.py tests/test_reliability_failures.py \
        tests/test_reliability_fuzz.py tests/test_branch.py tests/test_winch_system.py tests/test_system_description.py \
        tests/test_normals.py tests/test_census_overhead.py
fi
status=0
LD_PRELOAD="$preload" "$PYTHON" -m pytest -q -p no:cacheprovider --capture=sys "$@" \
    2> >(tee "$work/stderr.txt" >&2) || status=$?
wait  # the tee
if reports "$work/stderr.txt"; then
    echo "sanitize_native: sanitizer report(s) above" >&2
    status=1
fi
if [ "$status" -ne 0 ]; then
    echo "sanitize_native: FAILED (status $status)" >&2
fi
exit "$status"
