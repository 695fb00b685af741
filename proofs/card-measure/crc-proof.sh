#!/bin/sh
# The CRC-32 candidates in the no-panic proof (RELIABILITY.md, section 2): each file of
# crc-variants/ in place of core/src/crc32.rs (the crates added to eddy-core), then
# proofs/nopanic at the firmware's profile and at "s" (decode-only); prints whether it links
# and .text / .rodata (llvm-size). Restores core/src/crc32.rs and core/Cargo.toml at exit.
#   proofs/card-measure/crc-proof.sh      (needs rustup target thumbv7em-none-eabihf)
set -eu
cd "$(dirname "$0")/../.."
backup=$(mktemp -d)
cp core/src/crc32.rs core/Cargo.toml proofs/nopanic/Cargo.lock "$backup/"
trap 'cp "$backup/crc32.rs" core/src/; cp "$backup/Cargo.toml" core/; cp "$backup/Cargo.lock" proofs/nopanic/; rm -r "$backup"' EXIT
sed -i 's/^heapless.workspace = true$/heapless.workspace = true\ncrc = "3.4"\ncrc32fast = { version = "1.5", default-features = false }/' core/Cargo.toml
# the crc crate's three table implementations come from one file (crc-variants/crc-crate.rs)
for variant in ours crc-table1 crc-table16 crc-notable crc32fast; do
    case $variant in
        ours) cp "$backup/crc32.rs" core/src/crc32.rs ;;
        crc-table1) sed 's/^type Table = .*/type Table = crc::Table<1>;/' proofs/card-measure/crc-variants/crc-crate.rs > core/src/crc32.rs ;;
        crc-table16) sed 's/^type Table = .*/type Table = crc::Table<16>;/' proofs/card-measure/crc-variants/crc-crate.rs > core/src/crc32.rs ;;
        crc-notable) sed 's/^type Table = .*/type Table = crc::NoTable;/' proofs/card-measure/crc-variants/crc-crate.rs > core/src/crc32.rs ;;
        crc32fast) cp proofs/card-measure/crc-variants/crc32fast.rs core/src/crc32.rs ;;
    esac
    for profile in release size; do
        features=""; [ "$profile" = size ] && features="--features decode-only"
        if (cd proofs/nopanic && cargo build -q --profile "$profile" $features >/dev/null 2>&1); then
            sizes=$(llvm-size -A proofs/nopanic/target/thumbv7em-none-eabihf/$profile/eddy-core-nopanic |
                awk '$1==".text"{t=$2} $1==".rodata"{r=$2} END{print ".text " t ", .rodata " r}')
            echo "$variant $profile: links, $sizes"
        else
            echo "$variant $profile: FAILS (a panic path survives)"
        fi
    done
done
