//! rosbag2's sqlite3 storage (the `.db3` files ROS 2 Humble records by default): the
//! messages of one file in timestamp order, as [`LogMessage`]s like an MCAP file's; and
//! a writer of such bags, so tests hold the same data in both storages.
//!
//! The schema read is Humble's, which later distributions extend with columns and tables
//! this reader does not need: `topics(id, name, type, serialization_format,
//! offered_qos_profiles)` and `messages(id, topic_id, timestamp, data)`, where `data`
//! holds the serialised message exactly as an MCAP channel of encoding `cdr` does and
//! `timestamp` is the receive time (an MCAP message's log time). SQLite keeps no checksum
//! of a row, so a flipped bit inside a message's bytes is found only if it breaks the
//! message's decoding; damage to the database's structure is an error naming the file.

use crate::error::LogError;
use crate::log::{ChannelKind, Log, LogMessage};
use rusqlite::{Connection, OpenFlags};
use std::collections::{BTreeMap, HashMap};
use std::io::Read;
use std::path::{Path, PathBuf};

/// The first bytes of every SQLite 3 database file.
const SQLITE_MAGIC: &[u8; 16] = b"SQLite format 3\0";

/// Whether `file` is read by this module rather than as MCAP: a `.db3` name, or a file
/// that starts as an SQLite database does.
pub fn is_sqlite_file(file: &Path) -> bool {
    if file.extension().is_some_and(|x| x == "db3") {
        return true;
    }
    let mut start = [0u8; 16];
    std::fs::File::open(file)
        .and_then(|mut f| f.read_exact(&mut start))
        .is_ok_and(|()| &start == SQLITE_MAGIC)
}

fn invalid(file: &Path, problem: impl std::fmt::Display) -> LogError {
    LogError::Invalid {
        file: file.to_path_buf(),
        problem: problem.to_string(),
    }
}

/// What a failed query means for the user: a file that is not a rosbag2 database (or is
/// damaged), in SQLite's own words.
fn unreadable(file: &Path) -> impl Fn(rusqlite::Error) -> LogError + '_ {
    move |e| match &e {
        rusqlite::Error::SqliteFailure(_, Some(m)) if m.starts_with("no such") => invalid(
            file,
            format!(
                "not a rosbag2 sqlite3 database ({m}; rosbag2 writes the tables topics(id, \
                 name, type, serialization_format, …) and messages(id, topic_id, timestamp, \
                 data))"
            ),
        ),
        _ => invalid(
            file,
            format!("not a readable rosbag2 sqlite3 database: {e}"),
        ),
    }
}

/// One row of `topics`.
struct Topic {
    name: String,
    schema: String,
    encoding: String,
    kind: ChannelKind,
}

fn topics(db: &Connection, file: &Path) -> Result<HashMap<i64, Topic>, LogError> {
    let mut statement = db
        .prepare("SELECT id, name, type, serialization_format FROM topics")
        .map_err(unreadable(file))?;
    let rows = statement
        .query_map([], |row| {
            let (schema, encoding): (String, String) = (row.get(2)?, row.get(3)?);
            Ok((
                row.get::<_, i64>(0)?,
                Topic {
                    name: row.get(1)?,
                    kind: ChannelKind::classify(&schema, &encoding),
                    schema,
                    encoding,
                },
            ))
        })
        .map_err(unreadable(file))?;
    rows.collect::<Result<_, _>>().map_err(unreadable(file))
}

/// Streams every message of the `.db3` file `file` to `visit`, ordered by timestamp (as
/// `ros2 bag play` plays them; ties in insertion order). A message's `offset` is its row
/// id in `messages`: where to look in the database when it is bad.
pub fn for_each_message(
    file: &Path,
    visit: &mut dyn FnMut(&LogMessage<'_>) -> Result<(), LogError>,
) -> Result<(), LogError> {
    // Read-only: a reader must not leave a journal or a lock behind in the user's bag.
    let db = Connection::open_with_flags(
        file,
        OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX,
    )
    .map_err(|e| invalid(file, format!("cannot open as sqlite3: {e}")))?;
    let topics = topics(&db, file)?;
    let mut statement = db
        .prepare("SELECT id, topic_id, timestamp, data FROM messages ORDER BY timestamp, id")
        .map_err(unreadable(file))?;
    let mut rows = statement.query([]).map_err(unreadable(file))?;
    while let Some(row) = rows.next().map_err(unreadable(file))? {
        let ids = |row: &rusqlite::Row<'_>| -> rusqlite::Result<(i64, i64, i64)> {
            Ok((row.get(0)?, row.get(1)?, row.get(2)?))
        };
        let (id, topic_id, timestamp) = ids(row).map_err(unreadable(file))?;
        let topic = topics.get(&topic_id).ok_or_else(|| {
            invalid(
                file,
                format!("message {id} names topic id {topic_id}, which the topics table lacks"),
            )
        })?;
        let log_time_ns = u64::try_from(timestamp).map_err(|_| {
            invalid(
                file,
                format!(
                    "message {id} on {}: timestamp {timestamp} is negative",
                    topic.name
                ),
            )
        })?;
        let data = row
            .get_ref(3)
            .and_then(|v| v.as_blob().map_err(Into::into))
            .map_err(|e| {
                invalid(
                    file,
                    format!("message {id} on {}: data is not a blob: {e}", topic.name),
                )
            })?;
        visit(&LogMessage {
            file,
            topic: &topic.name,
            schema: &topic.schema,
            encoding: &topic.encoding,
            kind: topic.kind,
            log_time_ns,
            offset: id as u64,
            data,
        })?;
    }
    Ok(())
}

/// The tables ROS 2 Humble's recorder creates (rosbag2 0.15, schema version 3).
const HUMBLE_SCHEMA: &str = "
    CREATE TABLE schema(schema_version INTEGER PRIMARY KEY, ros_distro TEXT NOT NULL);
    INSERT INTO schema VALUES (3, 'humble');
    CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL,
        serialization_format TEXT NOT NULL, offered_qos_profiles TEXT NOT NULL);
    CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL,
        timestamp INTEGER NOT NULL, data BLOB NOT NULL);
    CREATE INDEX timestamp_idx ON messages (timestamp ASC);";

/// Writes every message of `log` into a rosbag2 sqlite3 bag at `dir` (created):
/// `dir/NAME_0.db3` in Humble's schema and the `metadata.yaml` the recorder writes beside
/// it, topics in the order they first appear. Each file is written under a temporary name
/// and renamed when complete, the database first. Returns the database's path.
pub fn write_bag(log: &Log, dir: &Path, name: &str) -> Result<PathBuf, LogError> {
    let db_name = format!("{name}_0.db3");
    let path = dir.join(&db_name);
    let partial = dir.join(format!(".{db_name}.partial-{}", std::process::id()));
    std::fs::create_dir_all(dir).map_err(|source| LogError::Open {
        file: dir.to_path_buf(),
        source,
    })?;
    let written = write_database(log, &partial, &path, &db_name);
    if written.is_err() {
        let _ = std::fs::remove_file(&partial);
    }
    let yaml = written?;
    let io = |file: &Path| {
        let file = file.to_path_buf();
        move |source| LogError::Open { file, source }
    };
    std::fs::rename(&partial, &path).map_err(io(&path))?;
    let metadata = dir.join("metadata.yaml");
    let partial_yaml = dir.join(format!(".metadata.yaml.partial-{}", std::process::id()));
    std::fs::write(&partial_yaml, yaml).map_err(io(&partial_yaml))?;
    std::fs::rename(&partial_yaml, &metadata).map_err(io(&metadata))?;
    Ok(path)
}

/// Writes the database of [`write_bag`] to `partial` (errors name `path`, the file being
/// made) and returns the text of its `metadata.yaml`.
fn write_database(
    log: &Log,
    partial: &Path,
    path: &Path,
    db_name: &str,
) -> Result<String, LogError> {
    let _ = std::fs::remove_file(partial);
    let failed = |e: rusqlite::Error| invalid(path, format!("writing the bag: {e}"));
    let mut db = Connection::open(partial).map_err(failed)?;
    db.execute_batch(HUMBLE_SCHEMA).map_err(failed)?;
    let tx = db.transaction().map_err(failed)?;
    // topic → (id, type, serialization format, messages)
    let mut topics: BTreeMap<String, (i64, String, String, u64)> = BTreeMap::new();
    let (mut first, mut last, mut count) = (u64::MAX, 0u64, 0u64);
    log.for_each_message(|m| {
        let next_id = topics.len() as i64 + 1;
        let entry = topics
            .entry(m.topic.to_string())
            .or_insert_with(|| (next_id, m.schema.to_string(), m.encoding.to_string(), 0));
        if entry.3 == 0 {
            tx.execute(
                "INSERT INTO topics VALUES (?1, ?2, ?3, ?4, '')",
                (entry.0, m.topic, &entry.1, &entry.2),
            )
            .map_err(failed)?;
        }
        entry.3 += 1;
        tx.execute(
            "INSERT INTO messages(topic_id, timestamp, data) VALUES (?1, ?2, ?3)",
            (entry.0, m.log_time_ns as i64, m.data),
        )
        .map_err(failed)?;
        (first, last, count) = (first.min(m.log_time_ns), last.max(m.log_time_ns), count + 1);
        Ok(())
    })?;
    tx.commit().map_err(failed)?;
    let first = if count == 0 { 0 } else { first };
    let mut yaml = format!(
        "rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: sqlite3\n  \
         duration:\n    nanoseconds: {}\n  starting_time:\n    nanoseconds_since_epoch: {first}\n  \
         message_count: {count}\n  topics_with_message_count:\n",
        last.saturating_sub(first)
    );
    let mut by_id: Vec<_> = topics.iter().collect();
    by_id.sort_by_key(|(_, t)| t.0);
    for (topic, (_, schema, encoding, messages)) in by_id {
        yaml.push_str(&format!(
            "    - topic_metadata:\n        name: {topic}\n        type: {schema}\n        \
             serialization_format: {encoding}\n        offered_qos_profiles: \"\"\n      \
             message_count: {messages}\n"
        ));
    }
    yaml.push_str(&format!(
        "  compression_format: \"\"\n  compression_mode: \"\"\n  relative_file_paths:\n    - {db_name}\n"
    ));
    db.close().map_err(|(_, e)| failed(e))?;
    Ok(yaml)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testlog::{CloudEncoding, CloudLayout, SyntheticDrive};

    /// Every message, in order, as (topic, schema, encoding, kind, log time, bytes).
    type Message = (String, String, String, ChannelKind, u64, Vec<u8>);

    fn messages(log: &Log) -> Vec<Message> {
        let mut out = Vec::new();
        log.for_each_message(|m| {
            out.push((
                m.topic.to_string(),
                m.schema.to_string(),
                m.encoding.to_string(),
                m.kind,
                m.log_time_ns,
                m.data.to_vec(),
            ));
            Ok(())
        })
        .unwrap();
        out
    }

    #[test]
    fn a_bag_holds_the_messages_of_the_mcap_in_the_same_order() {
        let dir = tempfile::tempdir().unwrap();
        let mcap = dir.path().join("drive.mcap");
        SyntheticDrive {
            duration_s: 1.0,
            azimuths: 20,
            ..SyntheticDrive::default()
        }
        .write(&mcap, &CloudEncoding::Ros2(CloudLayout::default()))
        .unwrap();
        let from_mcap = Log::open(&mcap).unwrap();
        let bag = dir.path().join("bag");
        let db = write_bag(&from_mcap, &bag, "drive").unwrap();
        assert!(is_sqlite_file(&db));
        assert!(!is_sqlite_file(&mcap));
        let from_bag = Log::open(&bag).unwrap();
        assert_eq!(from_bag.files(), std::slice::from_ref(&db));
        // Written under temporary names and renamed: nothing else is left in the bag.
        let mut left: Vec<_> = std::fs::read_dir(&bag)
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        left.sort();
        assert_eq!(left, ["drive_0.db3", "metadata.yaml"]);
        let (a, b) = (messages(&from_mcap), messages(&from_bag));
        assert!(a.len() > 50);
        assert_eq!(a, b);
        // The database file alone reads the same.
        assert_eq!(messages(&Log::open(&db).unwrap()), a);
    }

    #[test]
    fn a_database_without_the_tables_or_a_broken_file_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let other = dir.path().join("other.db3");
        Connection::open(&other)
            .unwrap()
            .execute_batch("CREATE TABLE t(x)")
            .unwrap();
        let err = Log::open(&other)
            .unwrap()
            .for_each_message(|_| Ok(()))
            .unwrap_err()
            .to_string();
        assert!(err.starts_with(&other.display().to_string()), "{err}");
        assert!(
            err.contains("not a rosbag2 sqlite3 database (no such table: topics"),
            "{err}"
        );
        let garbage = dir.path().join("garbage.db3");
        std::fs::write(&garbage, vec![0x5au8; 4096]).unwrap();
        let err = Log::open(&garbage)
            .unwrap()
            .for_each_message(|_| Ok(()))
            .unwrap_err()
            .to_string();
        assert!(err.starts_with(&garbage.display().to_string()), "{err}");
        assert!(err.contains("sqlite3"), "{err}");
    }
}
