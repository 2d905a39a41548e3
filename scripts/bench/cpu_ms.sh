#!/usr/bin/env bash
# CPU time (user + system) that one `medirl bench mdp` batch or one `medirl bench
# train-step` step costs the process, a figure that moves less than wall time on a shared
# machine: the CPU of a run with more repeats minus that of one with fewer, divided by the
# difference (mdp: 7 and 1 batches; train-step: `--repeats 4` and `--repeats 1`, each after
# one warm-up step).
# Usage: scripts/bench/cpu_ms.sh mdp|train-step cpu|cpu-reference|gpu [more bench flags].
# Used by docs/benchmarks.md.
set -euo pipefail
cd "$(dirname "$0")/../.."
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-$(mktemp -d)}"
bench=$1
backend=$2
shift 2
extra=("$@")
case "$bench" in
  mdp) few=1 many=7 unit=batch ;;
  train-step) few=1 many=4 unit=step ;;
  *) echo "cpu_ms.sh: the first argument is mdp or train-step, not '$bench'" >&2; exit 2 ;;
esac
cargo build --release -q
cpu_s() {
  /usr/bin/time -f "%U %S" ./target/release/medirl bench "$bench" --backend "$backend" \
    --repeats "$1" "${extra[@]}" 2>&1 >/dev/null | tail -1 | awk '{print $1 + $2}'
}
low=$(cpu_s "$few")
high=$(cpu_s "$many")
python3 -c "print(f'$backend: {($high - $low) / ($many - $few) * 1000:.0f} CPU-ms per $unit')"
