#!/bin/sh
# The numbers of ARCHITECTURE.md's "Dependencies" section for micromath, nalgebra and the
# CRC-32 crates (host, x86-64 default target). Instruction counts by callgrind, as
# core/count-instructions.sh: (I(13 runs) - I(3 runs)) / 10, so the setup cancels out.
#   proofs/card-measure/measure.sh        (from anywhere; needs valgrind and ../shared)
set -eu
cd "$(dirname "$0")"
cargo build --release -q
bin=target/release/eddy-card-measure
refs() {
    valgrind --tool=callgrind --callgrind-out-file=/dev/null "$bin" "$@" 2>&1 |
        sed -n 's/.*I *refs: *//p' | tr -d ,
}
"$bin" cos
printf '\n| one call: 208->64 plus 64->208 (*-4: on 4 vectors) | instructions |\n|---|---:|\n'
for imp in ours nalgebra ours-lanes4 nalgebra-block4; do
    "$bin" dense "$imp" 1
    a=$(refs dense "$imp" 3)
    b=$(refs dense "$imp" 13)
    printf '| %s | %s |\n' "$imp" "$(( (b - a) / 10 ))"
done
printf '\n| CRC-32 of an IQN payload (143,140 bytes) | instructions |\n|---|---:|\n'
for imp in ours crc-table1 crc-table16 crc-notable crc32fast; do
    "$bin" crc "$imp" 1
    a=$(refs crc "$imp" 3)
    b=$(refs crc "$imp" 13)
    printf '| %s | %s |\n' "$imp" "$(( (b - a) / 10 ))"
done
