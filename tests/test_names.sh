#!/usr/bin/env bash
# Fails on a Catch2 TEST_CASE name that holds a ';': CTest cuts a discovered test's name there,
# and the cut name selects no test. The name's string pieces, split over lines in the source,
# are joined first ("a " "b" is "a b").
set -euo pipefail
bad=0
for f in "$1"/tests/*.cpp; do
    if tr '\n' ' ' < "$f" | sed 's/"[[:space:]]*"//g' | grep -o 'TEST_CASE([[:space:]]*"[^"]*;[^"]*"'; then
        echo "in $f: a test name with ';' (CTest would cut it there)"
        bad=1
    fi
done
exit $bad
