//! rosbag2 sqlite3 bags (`storage_identifier: sqlite3`, ROS 2 Humble's default) read like
//! MCAP: the same drive written both ways gives the same `log inspect` channels, the same
//! `map`, the same `dataset build` samples and the same `infer --log` cost maps; a damaged
//! `.db3`, or an SQLite file that is not a bag, exits 2 naming the file.

mod cli_common;

use cli_common::{medirl, untrained_weights};
use medirl_data::dataset::shard::{ShardReader, ShardSample};
use medirl_data::log::rosbag2_sqlite::write_bag;
use medirl_data::log::Log;
use medirl_data::map::static_map::CHANNEL_NAMES;
use medirl_data::testlog::{CloudEncoding, CloudLayout, SyntheticDrive};
use serde_json::Value;
use std::path::Path;
use std::process::Output;

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn ok(run: Output) -> Output {
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    run
}

/// The samples of a shard, without the source log's name (the two inputs differ in it).
fn samples(shard: &Path) -> Vec<ShardSample> {
    let mut reader = ShardReader::open(shard).unwrap();
    reader
        .samples()
        .map(|s| ShardSample {
            source_log: String::new(),
            ..s.unwrap()
        })
        .collect()
}

/// Every message of a log as (topic, log time, bytes).
fn messages(log: &Path) -> Vec<(String, u64, Vec<u8>)> {
    let mut out = Vec::new();
    Log::open(log)
        .unwrap()
        .for_each_message(|m| {
            out.push((m.topic.to_string(), m.log_time_ns, m.data.to_vec()));
            Ok(())
        })
        .unwrap();
    out
}

#[test]
fn a_sqlite3_bag_reads_like_the_same_data_as_mcap() {
    let dir = tempfile::tempdir().unwrap();
    let mcap = dir.path().join("drive.mcap");
    SyntheticDrive {
        duration_s: 12.0,
        azimuths: 60,
        ..SyntheticDrive::default()
    }
    .write(&mcap, &CloudEncoding::Ros2(CloudLayout::default()))
    .unwrap();
    let bag = dir.path().join("bag");
    write_bag(&Log::open(&mcap).unwrap(), &bag, "drive").unwrap();
    let metadata = std::fs::read_to_string(bag.join("metadata.yaml")).unwrap();
    assert!(
        metadata.contains("storage_identifier: sqlite3"),
        "{metadata}"
    );

    let inspect = |log: &Path| -> Value {
        let run = ok(medirl()
            .args(["log", "inspect", s(log), "--json"])
            .output()
            .unwrap());
        serde_json::from_slice(&run.stdout).unwrap()
    };
    let (a, b) = (inspect(&mcap), inspect(&bag));
    assert_eq!(a["channels"], b["channels"]);
    assert_eq!(a["trajectory"], b["trajectory"]);
    assert_eq!(b["files"][0], s(&bag.join("drive_0.db3")));

    for (log, out) in [(&mcap, "map-mcap"), (&bag, "map-bag")] {
        ok(medirl()
            .args(["map", "--log", s(log), "--at", "2", "--out"])
            .arg(dir.path().join(out))
            .output()
            .unwrap());
    }
    let features = |out: &str| std::fs::read(dir.path().join(out).join("features.npy")).unwrap();
    assert_eq!(features("map-mcap"), features("map-bag"));

    for (log, out) in [(&mcap, "data-mcap"), (&bag, "data-bag")] {
        ok(medirl()
            .args(["dataset", "build", "--logs", s(log), "--out"])
            .arg(dir.path().join(out))
            .args(["--spacing", "2"])
            .output()
            .unwrap());
    }
    // The split hashes the log's name, which differs: compare all samples by start.
    let both = |out: &str| {
        let mut all = samples(&dir.path().join(out).join("train.shard"));
        all.extend(samples(&dir.path().join(out).join("test.shard")));
        all.sort_by_key(|s| s.start_ns);
        all
    };
    let (from_mcap, from_bag) = (both("data-mcap"), both("data-bag"));
    assert!(from_mcap.len() >= 2, "{} samples", from_mcap.len());
    assert_eq!(from_mcap.len(), from_bag.len());
    for (a, b) in from_mcap.iter().zip(&from_bag) {
        assert!(a == b, "the samples at {} ns differ", a.start_ns);
    }

    let weights = untrained_weights(dir.path(), CHANNEL_NAMES.len());
    for (log, out) in [(&mcap, "costs-mcap.mcap"), (&bag, "costs-bag.mcap")] {
        ok(medirl()
            .args(["infer", "--log", s(log), "--weights", s(&weights), "--out"])
            .arg(dir.path().join(out))
            .args(["--backend", "cpu"])
            .output()
            .unwrap());
    }
    let costs = |out: &str| messages(&dir.path().join(out));
    let from_mcap = costs("costs-mcap.mcap");
    assert_eq!(
        from_mcap.len(),
        3 * 13,
        "a map a second for 12 s, three messages each"
    );
    assert_eq!(from_mcap, costs("costs-bag.mcap"));
}

/// `log inspect` on `log`: exit 2, one error line naming the file and `expected`.
fn refused(log: &Path, file: &Path, expected: &str) {
    let run = medirl().args(["log", "inspect", s(log)]).output().unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr).into_owned();
    assert_eq!(run.status.code(), Some(2), "{stderr}");
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(
        stderr.contains(s(file)) && stderr.contains(expected),
        "{stderr}"
    );
}

#[test]
fn a_damaged_database_or_one_that_is_no_bag_exits_2_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let mcap = dir.path().join("drive.mcap");
    SyntheticDrive {
        duration_s: 2.0,
        azimuths: 30,
        ..SyntheticDrive::default()
    }
    .write(&mcap, &CloudEncoding::Ros2(CloudLayout::default()))
    .unwrap();
    let bag = dir.path().join("bag");
    let db = write_bag(&Log::open(&mcap).unwrap(), &bag, "drive").unwrap();
    let good = std::fs::read(&db).unwrap();

    // The SQLite header overwritten.
    let mut bytes = good.clone();
    bytes[..100].fill(0x5a);
    std::fs::write(&db, &bytes).unwrap();
    refused(&bag, &db, "not a readable rosbag2 sqlite3 database");
    // Cut short: the pages the schema points at are gone.
    std::fs::write(&db, &good[..good.len() / 3]).unwrap();
    refused(&bag, &db, "sqlite3 database");
    // An SQLite database of other tables, read as a file on its own.
    let other = dir.path().join("notes.db3");
    rusqlite::Connection::open(&other)
        .unwrap()
        .execute_batch("CREATE TABLE notes(text TEXT); INSERT INTO notes VALUES ('hi');")
        .unwrap();
    refused(
        &other,
        &other,
        "not a rosbag2 sqlite3 database (no such table: topics",
    );
}
