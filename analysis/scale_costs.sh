#!/usr/bin/env bash
# The per-log and per-sample costs of docs/scale.md: the first LOGS (default 13) of the
# paper-scale world simulated, built as one dataset, built as N parts (each part timed
# alone, by window and by log) and merged, and every merge compared with the whole build.
#   bash analysis/scale_costs.sh OUT [LOGS]      (needs a release build: cargo build --release)
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:?usage: analysis/scale_costs.sh OUT [LOGS]}
logs=${2:-13}
medirl=${MEDIRL:-target/release/medirl}
mkdir -p "$out"
sed "s/^logs = .*/logs = $logs/" datasets/sim-paper.toml > "$out/sim.toml"
now() { date +%s.%N; }
seconds() { python3 -c "print(round($2 - $1, 2))"; }

t0=$(now)
"$medirl" simulate --config "$out/sim.toml" --out "$out/logs" --force > /dev/null
t1=$(now)
echo "simulate $logs logs: $(seconds "$t0" "$t1") s"
"$medirl" dataset build --logs "$out"/logs/*.mcap --out "$out/whole" --force > "$out/whole.txt"
t2=$(now)
echo "dataset build, whole: $(seconds "$t1" "$t2") s; $(head -1 "$out/whole.txt")"
for by in window log; do
  for n in 2 4; do
    parts=()
    for ((i = 0; i < n; i++)); do
      a=$(now)
      "$medirl" dataset build --logs "$out"/logs/*.mcap --part "$i/$n" --part-by "$by" \
        --out "$out/$by-$n-$i" --force > /dev/null
      b=$(now)
      echo "dataset build --part $i/$n --part-by $by: $(seconds "$a" "$b") s"
      parts+=("$out/$by-$n-$i")
    done
    a=$(now)
    "$medirl" dataset merge "${parts[@]}" --out "$out/merged-$by-$n" --force > /dev/null
    b=$(now)
    same=identical
    for f in train.shard test.shard manifest.json; do
      cmp -s "$out/whole/$f" "$out/merged-$by-$n/$f" || same="DIFFERENT ($f)"
    done
    echo "dataset merge of $n parts by $by: $(seconds "$a" "$b") s; $same to the whole build"
  done
done
du -sh "$out/logs" "$out/whole" | sed 's/^/size: /'
