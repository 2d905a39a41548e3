//! The fast CPU path's memory over many training steps, measured by a counting allocator:
//! after the first steps (which size the per-thread scratch and the recycled buffers)
//! neither the heap left live after a step nor the peak within a step grows. Not timed.

use medirl_core::train::{Dataset, NetworkConfig, Sample, TrainConfig, Trainer};
use medirl_core::{Cell, Demonstration, FastCpuBackend, GridShape};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

/// The system allocator, counting the bytes live and the most live since the last reset.
struct Counting;

static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

// SAFETY: every call is forwarded to `System` unchanged; the counters only observe.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        // SAFETY: as `System::alloc`, with the caller's layout.
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            let live = LIVE.fetch_add(layout.size(), Ordering::Relaxed) + layout.size();
            PEAK.fetch_max(live, Ordering::Relaxed);
        }
        p
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `alloc` above with this layout.
        unsafe { System.dealloc(ptr, layout) };
        LIVE.fetch_sub(layout.size(), Ordering::Relaxed);
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

/// Eight maps of 12 × 16 with two feature channels and a diagonal-then-straight demonstration.
fn dataset() -> Dataset {
    let shape = GridShape::new(12, 16);
    let maps = (0..8)
        .map(|m| {
            (0..2 * shape.cells())
                .map(|i| ((i * 7 + m * 13) % 5) as f32 / 4.0)
                .collect()
        })
        .collect();
    let samples = (0..8)
        .map(|m| {
            let (start, goal) = (Cell::new(m % 12, 0), Cell::new(11 - m % 12, 15));
            let mut cells = vec![start];
            let mut c = start;
            while c != goal {
                let row = match c.row.cmp(&goal.row) {
                    std::cmp::Ordering::Less => c.row + 1,
                    std::cmp::Ordering::Greater => c.row - 1,
                    std::cmp::Ordering::Equal => c.row,
                };
                c = Cell::new(row, (c.col + 1).min(goal.col));
                cells.push(c);
            }
            Sample {
                map: m,
                demonstration: Demonstration::from_cells(shape, cells).unwrap(),
                negatives: Vec::new(),
            }
        })
        .collect();
    Dataset {
        shape,
        channels: 2,
        maps,
        samples,
    }
}

/// 1,000 batch-8 ms-fcn steps: the heap live after each step and the peak within each step
/// stay at what they were after the warm-up, within 64 KiB (what rayon's job queues and
/// the test's own bookkeeping may move).
#[test]
fn a_thousand_ms_fcn_steps_do_not_grow_the_heap() {
    let backend = FastCpuBackend::new();
    let data = dataset();
    let config = TrainConfig {
        seed: 3,
        epochs: 1,
        batch_size: 8,
        iterations: 24,
        network: NetworkConfig {
            preset: "ms-fcn".into(),
            ..NetworkConfig::default()
        },
        ..TrainConfig::default()
    };
    let mut trainer = Trainer::new(&backend, config, 2).unwrap();
    let step = |trainer: &mut Trainer<FastCpuBackend>| {
        PEAK.store(LIVE.load(Ordering::Relaxed), Ordering::Relaxed);
        trainer.epoch(&backend, &data, |_| {}).unwrap();
        (LIVE.load(Ordering::Relaxed), PEAK.load(Ordering::Relaxed))
    };
    for _ in 0..5 {
        step(&mut trainer);
    }
    let (live_warm, peak_warm) = step(&mut trainer);
    let (mut live_max, mut peak_max) = (0, 0);
    for _ in 0..1_000 {
        let (live, peak) = step(&mut trainer);
        live_max = live_max.max(live);
        peak_max = peak_max.max(peak);
    }
    println!(
        "after warm-up: {live_warm} B live, {peak_warm} B peak in a step; \
         over 1,000 steps at most {live_max} B live, {peak_max} B peak"
    );
    let slack = 64 * 1024;
    assert!(
        live_max <= live_warm + slack,
        "live heap grew from {live_warm} to {live_max} B"
    );
    assert!(
        peak_max <= peak_warm + slack,
        "peak heap in a step grew from {peak_warm} to {peak_max} B"
    );
}
