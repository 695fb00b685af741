#!/usr/bin/env bash
# The README's test command: installs what the tests need where it is missing, then runs
# every test of the workspace.
#
# Installs (only when missing):
#   - the Rust target thumbv7em-none-eabihf (rustup): the firmware images the QEMU tests run;
#   - qemu-system-arm (Debian package, apt-get; needs root or sudo): the emulated Cortex-M4
#     (mps2-an386) of tests/tests/firmware_parity.rs and tests/tests/end_to_end.rs;
#   - pymavlink (pip): the MAVLink peer of firmware-sim/cli/tests/mavlink_board.rs (the
#     firmware's MAVLink mode against an independent implementation).
# Then: cargo test --workspace --release, and the feature-gated test of eddy-core's quantised
# path (cargo test --release -p eddy-core --features quant --test quant).
#
# The golden and fidelity tests read ../shared/reference (the authors' reference data),
# next to the repository, as CI lays it out. `scripts/test.sh --setup-only` installs and stops.
set -euo pipefail
cd "$(dirname "$0")/.."
say() { echo "== test.sh: $*" >&2; }

if ! rustup target list --installed 2>/dev/null | grep -qx thumbv7em-none-eabihf; then
  say "installing the Rust target thumbv7em-none-eabihf"
  rustup target add thumbv7em-none-eabihf
fi
if ! command -v qemu-system-arm >/dev/null 2>&1; then
  say "installing qemu-system-arm (Debian package)"
  sudo=""
  [ "$(id -u)" -eq 0 ] || sudo="sudo"
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq qemu-system-arm >/dev/null
fi
qemu-system-arm --version | head -n 1 >&2
if ! python3 -c "import pymavlink" >/dev/null 2>&1; then
  say "installing pymavlink (pip): the independent MAVLink peer of firmware-sim/cli/tests/mavlink_board.rs"
  python3 -m pip install --quiet pymavlink
fi
if [ "${1:-}" = "--setup-only" ]; then
  say "set-up done"
  exit 0
fi

say "cargo test --workspace --release"
cargo test --workspace --release "$@"
say "cargo test --release -p eddy-core --features quant --test quant"
cargo test --release -p eddy-core --features quant --test quant
