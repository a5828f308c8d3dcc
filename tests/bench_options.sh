#!/usr/bin/env bash
# The benches refuse a bad option value before anything runs: a message that names the option,
# and exit status 2. Usage: bench_options.sh BIN_DIR
set -u
bin=$1
fail=0
check() {  # the text the message must hold, then the command
    local want=$1
    shift
    local out rc
    out=$("$@" 2>&1)
    rc=$?
    if [[ $rc -ne 2 || "$out" != *"$want"* ]]; then
        echo "FAIL: $* -> exit $rc: $out"
        fail=1
    else
        echo "ok: $* -> $out"
    fi
}
L="$bin/bench_liggghts"
check "--D takes a number" "$L" --D abc
check "--D takes a list" "$L" --D 10,
check "--grains takes a whole number from 1" "$L" --grains -5
check "--grains takes a whole number" "$L" --grains 2.5
check "--seeds takes a whole number" "$L" --seeds 1,x
check "--repeats takes a whole number from 1" "$L" --repeats 0
check "--discharge-s takes a number" "$L" --discharge-s inf
check "--threads takes a whole number" "$L" --threads ""
check "missing value: --d" "$L" --d
check "--fill takes rain or pack, not 'drip'" "$L" --fill drip
check "unknown option" "$L" --bogus 1
T="$bin/bench_dem_threads"
check "--order takes auto, z or x, not 'y'" "$T" --order y
check "--grains takes a number, not 'abc'" "$T" --grains abc
check "--repeats needs a value" "$T" --repeats
check "must be positive" "$T" --repeats 0
check "unknown option --bogus" "$T" --bogus 1
exit $fail
