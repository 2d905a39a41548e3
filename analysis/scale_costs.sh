#!/usr/bin/env bash
# The per-log and per-sample costs of docs/scale.md: the first LOGS (default 13) of the
# paper-scale world simulated, built as one dataset, built as N parts (each part timed
# alone, by window and by log) and merged, and every merge compared with the whole build.
# Each line gives wall seconds and CPU seconds (user + system): on a shared machine the
# CPU seconds are the steadier figure. OUT/logs is reused when it is there.
#   bash analysis/scale_costs.sh OUT [LOGS]      (needs a release build: cargo build --release)
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:?usage: analysis/scale_costs.sh OUT [LOGS]}
logs=${2:-13}
medirl=${MEDIRL:-target/release/medirl}
mkdir -p "$out"
sed "s/^logs = .*/logs = $logs/" datasets/sim-paper.toml > "$out/sim.toml"
# Runs a command quietly; prints "WALL s wall, CPU s CPU".
timed() {
  /usr/bin/time -f "%e %U %S" -o "$out/.time" "$@" > "$out/.stdout"
  tail -1 "$out/.time" | awk '{printf "%.1f s wall, %.1f s CPU", $1, $2 + $3}'
}

if [ -d "$out/logs" ]; then
  echo "simulate: reusing $out/logs"
else
  echo "simulate $logs logs: $(timed "$medirl" simulate --config "$out/sim.toml" --out "$out/logs")"
fi
echo "dataset build, whole: $(timed "$medirl" dataset build --logs "$out"/logs/*.mcap \
  --out "$out/whole" --force); $(head -1 "$out/.stdout")"
for by in window log; do
  for n in 2 4; do
    parts=()
    for ((i = 0; i < n; i++)); do
      said=$(timed "$medirl" dataset build --logs "$out"/logs/*.mcap --part "$i/$n" \
        --part-by "$by" --out "$out/$by-$n-$i" --force)
      echo "dataset build --part $i/$n --part-by $by: $said; $(head -1 "$out/.stdout" | sed 's/.*: //')"
      parts+=("$out/$by-$n-$i")
    done
    said=$(timed "$medirl" dataset merge "${parts[@]}" --out "$out/merged-$by-$n" --force)
    same=identical
    for f in train.shard test.shard manifest.json; do
      cmp -s "$out/whole/$f" "$out/merged-$by-$n/$f" || same="DIFFERENT ($f)"
    done
    echo "dataset merge of $n parts by $by: $said; $same to the whole build"
  done
done
du -sh "$out/logs" "$out/whole" | sed 's/^/size: /'
