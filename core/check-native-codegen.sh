#!/bin/sh
# Guards the target-cpu=native build against the pitfall of issue 7: LLVM vectorising the
# register tile across the fractions and gathering the accumulators (8x slower than the
# default SSE2 build in a prototype). Builds the instruction-count example with
# `-C target-cpu=native` and fails if any gather instruction appears in eddy-core's code
# (its own functions and the run-time selected kernels, inlined into pulp's `vectorize`).
#   core/check-native-codegen.sh          (from the workspace root; needs objdump)
# The timing guard is the bench: `RUSTFLAGS="-C target-cpu=native" cargo bench -p eddy-core`
# must be faster than the default build's (BENCHMARKS.md has both).
set -eu
target="${CARGO_TARGET_DIR:-target}/native-codegen"
CARGO_TARGET_DIR="$target" RUSTFLAGS="-C target-cpu=native" \
    cargo build --release -q -p eddy-core --example count_decision
bin="$target/release/examples/count_decision"
gathers=$(objdump -d --no-show-raw-insn -C "$bin" | awk '
    /^[0-9a-f]+ <.*>:$/ { in_core = ($0 ~ /eddy_core|pulp::x86::v[34]::V[34]::vectorize/) }
    in_core && /gather/ { n++ }
    END { print n + 0 }')
wide=$(objdump -d --no-show-raw-insn -C "$bin" | grep -c 'zmm\|ymm' || true)
echo "native build: $gathers gather instructions in eddy-core ($wide instructions on ymm/zmm registers)"
[ "$gathers" -eq 0 ]
