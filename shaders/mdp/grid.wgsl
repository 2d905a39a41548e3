// The grid and the per-map task table, shared by every MDP kernel (prepended by the host).
// Mirrors crates/medirl-gpu/src/mdp/mod.rs (`Params`, `Task`).

struct Params {
    height: u32,
    width: u32,
    maps: u32,
    // height·width: the stride between maps in every [map][row][col] array.
    cells: u32,
}

struct Task {
    start: u32,
    goal: u32,
    discount: f32,
    // The demonstration's moves live at [demo_offset, demo_offset + demo_moves) of the
    // demonstration arrays.
    demo_offset: u32,
    demo_moves: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

// −∞ as stored on the GPU: WGSL may assume infinities never occur, so a finite sentinel
// stands for "unreachable" and anything at or below half of it is treated as such.
const UNREACHABLE: f32 = -1e30;
const REACHABLE_ABOVE: f32 = -5e29;

// The canonical moves N NE E SE S SW W NW as (Δrow, Δcol) and their lengths.
const MOVE_DROW = array<i32, 8>(-1, -1, 0, 1, 1, 1, 0, -1);
const MOVE_DCOL = array<i32, 8>(0, 1, 1, 1, 0, -1, -1, -1);
const MOVE_LENGTH = array<f32, 8>(1.0, 1.41421356, 1.0, 1.41421356, 1.0, 1.41421356, 1.0, 1.41421356);

// The cell `(row, col) + move a` as a state index, or -1 when the move leaves the grid.
fn neighbour(row: u32, col: u32, a: u32) -> i32 {
    let r = i32(row) + MOVE_DROW[a];
    let c = i32(col) + MOVE_DCOL[a];
    if (r < 0 || c < 0 || r >= i32(params.height) || c >= i32(params.width)) {
        return -1;
    }
    return r * i32(params.width) + c;
}

// The cell that reaches `(row, col)` by move a, or -1 when it lies off the grid.
fn predecessor(row: u32, col: u32, a: u32) -> i32 {
    let r = i32(row) - MOVE_DROW[a];
    let c = i32(col) - MOVE_DCOL[a];
    if (r < 0 || c < 0 || r >= i32(params.height) || c >= i32(params.width)) {
        return -1;
    }
    return r * i32(params.width) + c;
}

// Cells of a row one sweep or forward-step invocation updates: a strip of STRIP consecutive
// cells. Neighbouring cells share neighbours, so a strip loads 3·(STRIP + 2) values instead
// of 8·STRIP. On software adapters every load is a per-lane loop with a bounds check, and
// loads, not exp, are what a sweep spends its time on (docs/benchmarks.md). Mirrors
// `STRIP` in crates/medirl-gpu/src/mdp/mod.rs.
const STRIP: u32 = 4u;
// The columns a strip reads: one more on each side.
const STRIP_WINDOW: u32 = 6u;

// Which strip an invocation of a strip kernel updates: x runs over [row][strip], y over maps.
struct StripAt {
    map: u32,
    row: u32,
    // The strip's first column.
    col0: u32,
    // False for the invocations past the last strip of the last row.
    inside: bool,
}

fn strip_at(id: vec3<u32>) -> StripAt {
    let strips = (params.width + STRIP - 1u) / STRIP;
    var at: StripAt;
    at.map = id.y;
    at.row = id.x / strips;
    at.col0 = (id.x - at.row * strips) * STRIP;
    at.inside = id.x < params.height * strips && id.y < params.maps;
    return at;
}
