#!/bin/sh
# Instructions per decision of every case of benches/decide.rs, by callgrind (stable under
# load; valgrind does not run AVX-512, so use it on the default target or with AVX2 at most).
#   core/count-instructions.sh [CASE...]        (from the workspace root)
# The IQN runs the kernels the CPU valgrind emulates offers (AVX2 under valgrind); set
# EDDY_KERNELS=baseline to count the build's own (SSE2 on the default target).
# One decision = (I(13 decisions) - I(3 decisions)) / 10: the setup cancels out.
set -eu
target="${CARGO_TARGET_DIR:-target}"
cargo build --release -q -p eddy-core --example count_decision
bin="$target/release/examples/count_decision"
cases="$*"
[ -n "$cases" ] || cases="$("$bin" list)"
refs() {
    valgrind --tool=callgrind --callgrind-out-file=/dev/null "$bin" "$1" "$2" 2>&1 |
        sed -n 's/.*I *refs: *//p' | tr -d ,
}
printf '| case | instructions per decision |\n|---|---:|\n'
for case in $cases; do
    a=$(refs "$case" 3)
    b=$(refs "$case" 13)
    printf '| %s | %s |\n' "$case" "$(( (b - a) / 10 ))"
done
