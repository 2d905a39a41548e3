//! Corrupted shards are refused: random bit flips and overwritten spans anywhere in a
//! current-version shard make opening it or reading one of its samples fail, naming the
//! file, and the sample when the damage lies inside a record.

use medirl_core::Cell;
use medirl_data::dataset::sample_truth::SampleTruth;
use medirl_data::dataset::shard::{ShardError, ShardHeader, ShardReader, ShardSample, ShardWriter};
use proptest::prelude::*;
use std::path::Path;

/// A 5 × 7 shard of three samples, the middle one with ground truth; returns its bytes
/// and where each record starts.
fn clean_shard(path: &Path) -> (Vec<u8>, Vec<u64>) {
    let header = ShardHeader {
        rows: 5,
        cols: 7,
        cell_size_m: 0.5,
        channel_names: vec!["mean_height".into(), "visibility".into(), "c".into()],
    };
    let mut w = ShardWriter::create(path, header).unwrap();
    for i in 0..3usize {
        w.push(&ShardSample {
            start_ns: 7_000 + i as i64,
            features: (0..3 * 35).map(|v| (v * (i + 1)) as f32 * 0.125).collect(),
            cells: (0..4).map(|r| Cell::new(4 - r, i + r)).collect(),
            source_log: format!("log{i}.mcap"),
            driver_id: "d1".into(),
            cut: i == 2,
            ground_truth: (i == 1).then(|| SampleTruth {
                hidden_cost: (0..35).map(|v| v as f32).collect(),
                traversable: (0..35).map(|v| (v % 2) as u8).collect(),
            }),
        })
        .unwrap();
    }
    w.finish().unwrap();
    let mut r = ShardReader::open(path).unwrap();
    // Record i starts where the index says; read them back to know the layout.
    let mut offsets = Vec::new();
    let bytes = std::fs::read(path).unwrap();
    let index_offset = u64::from_le_bytes(bytes[40..48].try_into().unwrap());
    for i in 0..r.len() {
        let at = (index_offset + 8 * i) as usize;
        offsets.push(u64::from_le_bytes(bytes[at..at + 8].try_into().unwrap()));
        r.get(i).unwrap();
    }
    (bytes, offsets)
}

/// Opens `path` and reads every sample; the first error, if any.
fn read_all(path: &Path) -> Option<ShardError> {
    let mut r = match ShardReader::open(path) {
        Ok(r) => r,
        Err(e) => return Some(e),
    };
    (0..r.len()).find_map(|i| r.get(i).err())
}

#[derive(Clone, Debug)]
enum Corruption {
    /// (position, bit) pairs, each flipped.
    Flips(Vec<(usize, u8)>),
    /// Bytes written from a position on.
    Span(usize, Vec<u8>),
}

fn corruption() -> impl Strategy<Value = Corruption> {
    prop_oneof![
        prop::collection::vec((any::<usize>(), 0u8..8), 1..6).prop_map(Corruption::Flips),
        (any::<usize>(), prop::collection::vec(any::<u8>(), 1..48))
            .prop_map(|(at, bytes)| Corruption::Span(at, bytes)),
    ]
}

/// Applies `c` to `bytes`; the first and last bytes it changed, or `None` if it changed
/// nothing (an even number of flips of one bit, a span equal to what it overwrote).
fn apply(c: &Corruption, bytes: &mut [u8]) -> Option<(usize, usize)> {
    let clean = bytes.to_vec();
    match c {
        Corruption::Flips(flips) => {
            for &(at, bit) in flips {
                bytes[at % clean.len()] ^= 1 << bit;
            }
        }
        Corruption::Span(at, span) => {
            let at = at % clean.len();
            for (k, &v) in span.iter().enumerate().take(clean.len() - at) {
                bytes[at + k] = v;
            }
        }
    }
    let changed: Vec<usize> = (0..clean.len()).filter(|&i| bytes[i] != clean[i]).collect();
    Some((*changed.first()?, *changed.last()?))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    #[test]
    fn every_corruption_is_detected(c in corruption()) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("corrupt.shard");
        let (mut bytes, offsets) = clean_shard(&path);
        let index_offset = u64::from_le_bytes(bytes[40..48].try_into().unwrap()) as usize;
        let Some((first, last)) = apply(&c, &mut bytes) else {
            return Ok(());
        };
        std::fs::write(&path, &bytes).unwrap();
        let err = read_all(&path);
        prop_assert!(err.is_some(), "{c:?} changed bytes {first}..={last} and was read");
        let msg = err.unwrap().to_string();
        prop_assert!(msg.starts_with(&path.display().to_string()), "{msg}");
        // Damage inside one record (and nowhere else) names that record's sample.
        let record_of = |b: usize| {
            (b >= offsets[0] as usize && b < index_offset)
                .then(|| offsets.iter().rposition(|&o| o as usize <= b).unwrap())
        };
        if let (Some(i), Some(j)) = (record_of(first), record_of(last)) {
            if i == j {
                prop_assert!(msg.contains(&format!("sample {i}:")), "{c:?}: {msg}");
            }
        }
    }
}

#[test]
fn truncations_are_detected_at_every_length() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("t.shard");
    let (bytes, _) = clean_shard(&path);
    for len in 0..bytes.len() {
        std::fs::write(&path, &bytes[..len]).unwrap();
        assert!(read_all(&path).is_some(), "cut to {len} bytes and read");
    }
}
