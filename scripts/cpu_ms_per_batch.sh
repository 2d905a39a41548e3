#!/usr/bin/env bash
# CPU time one `medirl bench mdp` batch costs the process (user + system), a figure that
# moves less than wall time on a shared machine: (CPU of 7 repeats − CPU of 1) / 6.
# Usage: scripts/cpu_ms_per_batch.sh gpu|cpu|cpu-reference [more bench mdp flags]. Used by docs/benchmarks.md.
set -euo pipefail
cd "$(dirname "$0")/.."
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-$(mktemp -d)}"
backend=$1
shift
extra=("$@")
cargo build --release -q
cpu_s() {
  /usr/bin/time -f "%U %S" ./target/release/medirl bench mdp --backend "$backend" --repeats "$1" "${extra[@]}" \
    2>&1 >/dev/null | tail -1 | awk '{print $1 + $2}'
}
one=$(cpu_s 1)
seven=$(cpu_s 7)
python3 -c "print(f'$backend: {($seven - $one) / 6 * 1000:.0f} CPU-ms per batch')"
