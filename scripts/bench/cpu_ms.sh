#!/usr/bin/env bash
# CPU time one `medirl bench train-step` step costs the process (user + system), a figure
# that moves less than wall time on a shared machine: (CPU of 5 steps − CPU of 2) / 3
# (`--repeats 4` and `--repeats 1`, each after one warm-up step).
# Usage: scripts/cpu_ms_per_step.sh cpu|cpu-reference|gpu [more bench train-step flags].
# Used by docs/benchmarks.md.
set -euo pipefail
cd "$(dirname "$0")/.."
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-$(mktemp -d)}"
backend=$1
shift
extra=("$@")
cargo build --release -q
cpu_s() {
  /usr/bin/time -f "%U %S" ./target/release/medirl bench train-step --backend "$backend" --repeats "$1" "${extra[@]}" \
    2>&1 >/dev/null | tail -1 | awk '{print $1 + $2}'
}
two=$(cpu_s 1)
five=$(cpu_s 4)
python3 -c "print(f'$backend: {($five - $two) / 3 * 1000:.0f} CPU-ms per step')"
