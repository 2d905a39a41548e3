#!/usr/bin/env bash
# What bounds the MDP kernels on this adapter? Rebuilds `medirl` with variants of the soft
# VI sweep and the forward step that drop one kind of work each, runs
# `medirl bench mdp --backend gpu` on each, and prints their GPU times per sweep / step.
# The variants compute wrong numbers on purpose: they exist only to time the parts.
# The shaders are restored on exit; run it on a clean checkout. Used by docs/benchmarks.md.
set -euo pipefail
cd "$(dirname "$0")/../.."
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-$(mktemp -d)}"
SVI=shaders/mdp/soft_value_iteration.wgsl
EV=shaders/mdp/expected_visitation.wgsl
SAVE=$(mktemp -d)
cp "$SVI" "$EV" "$SAVE/"
restore() {
  cp "$SAVE/soft_value_iteration.wgsl" "$SVI"
  cp "$SAVE/expected_visitation.wgsl" "$EV"
  cargo build --release -q 2>/dev/null || true
}
trap restore EXIT
ARGS=(--backend gpu --batch 8 --size 100 --iterations 150 --repeats "${REPEATS:-5}")

run() {
  cargo build --release -q
  ./target/release/medirl bench mdp "${ARGS[@]}" 2>/dev/null | python3 -c "
import json, sys
d = json.load(sys.stdin)
g = d['gpu']
print(f\"| $1 | {g['sweep_us']:.0f} | {g['forward_step_us']:.0f} | {d['ms_per_batch']:.0f} |\")"
}

patch() { # patch FILE PYTHON-OLD PYTHON-NEW: replace one exact snippet
  python3 - "$@" <<'PY'
import sys
path, old, new = sys.argv[1:4]
text = open(path).read()
assert old in text, f"{path}: snippet not found: {old}"
open(path, "w").write(text.replace(old, new))
PY
}
reset() { cp "$SAVE/soft_value_iteration.wgsl" "$SVI"; cp "$SAVE/expected_visitation.wgsl" "$EV"; }

echo "| variant | sweep µs | forward step µs | ms per batch |"
echo "| --- | --- | --- | --- |"
run "as shipped"

# The sweep without exp and log: the logsumexp becomes a max (plus a term that keeps the
# eight Q values live, so the compiler cannot drop their loads).
patch "$SVI" "exp(sq.q0 - m) + exp(sq.q1 - m) + exp(sq.q2 - m) + exp(sq.q3 - m)
        + exp(sq.q4 - m) + exp(sq.q5 - m) + exp(sq.q6 - m) + exp(sq.q7 - m)" \
  "(sq.q0 - m) + (sq.q1 - m) + (sq.q2 - m) + (sq.q3 - m)
        + (sq.q4 - m) + (sq.q5 - m) + (sq.q6 - m) + (sq.q7 - m)"
patch "$SVI" "m + log(total)" "m + 1e-30 * total"
run "sweep without exp/log"
reset

# The sweep with its 18 neighbour loads made uniform (one address for every lane).
patch "$SVI" "let v = values_in[row_base + u32(clamp(c, 0, i32(params.width) - 1))];" \
  "let v = values_in[0] + f32(c) * 1e-9;"
run "sweep, neighbour loads uniform"
reset

# The floor: a sweep that loads r(s) and V(s) and stores one value (same dispatch, same
# strips); the neighbour loads, exp and log all go.
patch "$SVI" "values_out[base + s] = select(soft_max(o), 0.0, s == task.goal);" \
  "values_out[base + s] = straight + 1e-30 * values_in[base + s];"
run "sweep floor: load r and V, store"
reset

# The forward step without its two inflow (π) loads a cell.
patch "$EV" "let p0 = inflow[(base + s) * 2u];
            let p1 = inflow[(base + s) * 2u + 1u];" \
  "let p0 = vec4<f32>(0.1);
            let p1 = inflow[0];"
run "step without π loads"
reset
