//! `foxglove.Grid`, the message Foxglove draws a 2-D field with: its schema as the
//! serialised `google.protobuf.FileDescriptorSet` an MCAP `protobuf` schema record holds,
//! and its encoding. Both are written by hand with [`ProtoWriter`] from the official
//! `.proto` files (foxglove/schemas: Grid, Pose, Vector2, Vector3, Quaternion,
//! PackedElementField, and google/protobuf/timestamp.proto), so no protobuf compiler or
//! code generator enters the build.

use crate::pose::Transform;
use crate::wire::protobuf::ProtoWriter;

/// The schema name of the message, as Foxglove recognises it.
pub const GRID_SCHEMA_NAME: &str = "foxglove.Grid";

/// `FieldDescriptorProto.Type` values used by the Foxglove schemas.
#[derive(Clone, Copy)]
enum FieldType {
    Double = 1,
    Int64 = 3,
    Int32 = 5,
    Fixed32 = 7,
    String = 9,
    Message = 11,
    Bytes = 12,
    Enum = 14,
}

/// One field of a message: name, number, type, and the full type name for messages and
/// enums (`.package.Name`).
struct Field {
    name: &'static str,
    number: u32,
    kind: FieldType,
    type_name: Option<&'static str>,
    repeated: bool,
}

const fn field(name: &'static str, number: u32, kind: FieldType) -> Field {
    Field {
        name,
        number,
        kind,
        type_name: None,
        repeated: false,
    }
}

const fn message_field(name: &'static str, number: u32, type_name: &'static str) -> Field {
    Field {
        name,
        number,
        kind: FieldType::Message,
        type_name: Some(type_name),
        repeated: false,
    }
}

/// `DescriptorProto`: name, fields (1, 2), and nested enums (4).
fn message_descriptor(name: &str, fields: &[Field], enums: &[Vec<u8>]) -> Vec<u8> {
    let mut m = ProtoWriter::default();
    m.bytes_field(1, name.as_bytes());
    for f in fields {
        let mut d = ProtoWriter::default();
        d.bytes_field(1, f.name.as_bytes());
        d.varint_field(3, u64::from(f.number));
        // LABEL_OPTIONAL = 1, LABEL_REPEATED = 3.
        d.varint_field(4, if f.repeated { 3 } else { 1 });
        d.varint_field(5, f.kind as u64);
        if let Some(t) = f.type_name {
            d.bytes_field(6, t.as_bytes());
        }
        d.bytes_field(10, json_name(f.name).as_bytes());
        m.bytes_field(2, &d.finish());
    }
    for e in enums {
        m.bytes_field(4, e);
    }
    m.finish()
}

/// protoc's `json_name`: lowerCamelCase of the field name.
fn json_name(name: &str) -> String {
    let mut out = String::with_capacity(name.len());
    let mut upper = false;
    for c in name.chars() {
        if c == '_' {
            upper = true;
        } else if upper {
            out.extend(c.to_uppercase());
            upper = false;
        } else {
            out.push(c);
        }
    }
    out
}

/// `EnumDescriptorProto` with its values in order.
fn enum_descriptor(name: &str, values: &[(&str, u64)]) -> Vec<u8> {
    let mut e = ProtoWriter::default();
    e.bytes_field(1, name.as_bytes());
    for (value, number) in values {
        let mut v = ProtoWriter::default();
        v.bytes_field(1, value.as_bytes());
        v.varint_field(2, *number);
        e.bytes_field(2, &v.finish());
    }
    e.finish()
}

/// `FileDescriptorProto` of one proto3 file holding one message.
fn file_descriptor(name: &str, package: &str, dependencies: &[&str], message: &[u8]) -> Vec<u8> {
    let mut f = ProtoWriter::default();
    f.bytes_field(1, name.as_bytes());
    f.bytes_field(2, package.as_bytes());
    for d in dependencies {
        f.bytes_field(3, d.as_bytes());
    }
    f.bytes_field(4, message);
    f.bytes_field(12, b"proto3");
    f.finish()
}

/// The `FileDescriptorSet` of `foxglove.Grid` and every file it imports, dependencies
/// first, as Foxglove's own MCAP writers store it.
pub fn grid_file_descriptor_set() -> Vec<u8> {
    use FieldType as T;
    let timestamp = file_descriptor(
        "google/protobuf/timestamp.proto",
        "google.protobuf",
        &[],
        &message_descriptor(
            "Timestamp",
            &[field("seconds", 1, T::Int64), field("nanos", 2, T::Int32)],
            &[],
        ),
    );
    let xyz = [
        field("x", 1, T::Double),
        field("y", 2, T::Double),
        field("z", 3, T::Double),
    ];
    let vector3 = file_descriptor(
        "foxglove/Vector3.proto",
        "foxglove",
        &[],
        &message_descriptor("Vector3", &xyz, &[]),
    );
    let quaternion = file_descriptor(
        "foxglove/Quaternion.proto",
        "foxglove",
        &[],
        &message_descriptor(
            "Quaternion",
            &[
                field("x", 1, T::Double),
                field("y", 2, T::Double),
                field("z", 3, T::Double),
                field("w", 4, T::Double),
            ],
            &[],
        ),
    );
    let pose = file_descriptor(
        "foxglove/Pose.proto",
        "foxglove",
        &["foxglove/Quaternion.proto", "foxglove/Vector3.proto"],
        &message_descriptor(
            "Pose",
            &[
                message_field("position", 1, ".foxglove.Vector3"),
                message_field("orientation", 2, ".foxglove.Quaternion"),
            ],
            &[],
        ),
    );
    let vector2 = file_descriptor(
        "foxglove/Vector2.proto",
        "foxglove",
        &[],
        &message_descriptor(
            "Vector2",
            &[field("x", 1, T::Double), field("y", 2, T::Double)],
            &[],
        ),
    );
    let numeric_type = enum_descriptor(
        "NumericType",
        &[
            ("UNKNOWN", 0),
            ("UINT8", 1),
            ("INT8", 2),
            ("UINT16", 3),
            ("INT16", 4),
            ("UINT32", 5),
            ("INT32", 6),
            ("FLOAT32", 7),
            ("FLOAT64", 8),
        ],
    );
    let packed_element_field = file_descriptor(
        "foxglove/PackedElementField.proto",
        "foxglove",
        &[],
        &message_descriptor(
            "PackedElementField",
            &[
                field("name", 1, T::String),
                field("offset", 2, T::Fixed32),
                Field {
                    type_name: Some(".foxglove.PackedElementField.NumericType"),
                    ..field("type", 3, T::Enum)
                },
            ],
            &[numeric_type],
        ),
    );
    let grid = file_descriptor(
        "foxglove/Grid.proto",
        "foxglove",
        &[
            "foxglove/PackedElementField.proto",
            "foxglove/Pose.proto",
            "foxglove/Vector2.proto",
            "google/protobuf/timestamp.proto",
        ],
        &message_descriptor(
            "Grid",
            &[
                message_field("timestamp", 1, ".google.protobuf.Timestamp"),
                field("frame_id", 2, T::String),
                message_field("pose", 3, ".foxglove.Pose"),
                field("column_count", 4, T::Fixed32),
                message_field("cell_size", 5, ".foxglove.Vector2"),
                field("row_stride", 6, T::Fixed32),
                field("cell_stride", 7, T::Fixed32),
                Field {
                    repeated: true,
                    ..message_field("fields", 8, ".foxglove.PackedElementField")
                },
                field("data", 9, T::Bytes),
            ],
            &[],
        ),
    );
    let mut set = ProtoWriter::default();
    for file in [
        timestamp,
        vector3,
        quaternion,
        pose,
        vector2,
        packed_element_field,
        grid,
    ] {
        set.bytes_field(1, &file);
    }
    set.finish()
}

/// `PackedElementField.NumericType.FLOAT32`.
const FLOAT32: u64 = 7;

/// A grid of one `float32` field per cell, in Foxglove's layout: `rows` rows of
/// `columns` cells, row-major, row 0 and column 0 at the corner `world_from_grid` places.
pub struct GridMessage<'a> {
    pub stamp_ns: i64,
    pub frame_id: &'a str,
    /// Pose of the grid's corner (cell (0, 0)'s outer corner) in `frame_id`; the grid
    /// lies in its x–y plane, columns along x, rows along y.
    pub world_from_grid: Transform,
    pub columns: usize,
    pub cell_size_m: f64,
    pub field_name: &'a str,
    /// `rows × columns` values in the grid's own row order.
    pub values: &'a [f32],
}

/// Encodes `google.protobuf.Timestamp` (nanoseconds always in [0, 1e9)).
fn timestamp(stamp_ns: i64) -> Vec<u8> {
    let mut t = ProtoWriter::default();
    // int64 as a varint: two's complement, so a time before 1970 survives.
    t.varint_field(1, stamp_ns.div_euclid(1_000_000_000) as u64);
    t.varint_field(2, stamp_ns.rem_euclid(1_000_000_000) as u64);
    t.finish()
}

/// Encodes `foxglove.Pose`.
pub fn pose(t: &Transform) -> Vec<u8> {
    let mut position = ProtoWriter::default();
    for (number, v) in (1..).zip(t.translation) {
        position.double_field(number, v);
    }
    let mut orientation = ProtoWriter::default();
    for (number, v) in (1..).zip(t.rotation) {
        orientation.double_field(number, v);
    }
    let mut p = ProtoWriter::default();
    p.bytes_field(1, &position.finish());
    p.bytes_field(2, &orientation.finish());
    p.finish()
}

/// Encodes a [`GridMessage`] as `foxglove.Grid`.
pub fn encode_grid(grid: &GridMessage<'_>) -> Vec<u8> {
    let cell_stride = 4u32;
    let row_stride = cell_stride * grid.columns as u32;
    let mut w = ProtoWriter::default();
    w.bytes_field(1, &timestamp(grid.stamp_ns));
    w.bytes_field(2, grid.frame_id.as_bytes());
    w.bytes_field(3, &pose(&grid.world_from_grid));
    w.fixed32_field(4, grid.columns as u32);
    let mut cell = ProtoWriter::default();
    cell.double_field(1, grid.cell_size_m);
    cell.double_field(2, grid.cell_size_m);
    w.bytes_field(5, &cell.finish());
    w.fixed32_field(6, row_stride);
    w.fixed32_field(7, cell_stride);
    let mut f = ProtoWriter::default();
    f.bytes_field(1, grid.field_name.as_bytes());
    f.fixed32_field(2, 0);
    f.varint_field(3, FLOAT32);
    w.bytes_field(8, &f.finish());
    let data: Vec<u8> = grid.values.iter().flat_map(|v| v.to_le_bytes()).collect();
    w.bytes_field(9, &data);
    w.finish()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::protobuf::{FieldIter, WireValue};

    fn fields(bytes: &[u8]) -> Vec<(u32, WireValue<'_>)> {
        FieldIter::new(bytes).collect::<Result<_, _>>().unwrap()
    }

    fn text(v: &WireValue<'_>) -> String {
        match v {
            WireValue::Bytes(b) => String::from_utf8(b.to_vec()).unwrap(),
            other => panic!("not a string: {other:?}"),
        }
    }

    #[test]
    fn the_descriptor_set_names_every_file_grid_imports_before_grid() {
        let set = grid_file_descriptor_set();
        let names: Vec<String> = fields(&set)
            .iter()
            .map(|(n, file)| {
                assert_eq!(*n, 1);
                let WireValue::Bytes(file) = file else {
                    panic!()
                };
                text(&fields(file).iter().find(|(n, _)| *n == 1).unwrap().1)
            })
            .collect();
        assert_eq!(names.last().unwrap(), "foxglove/Grid.proto");
        for import in [
            "foxglove/PackedElementField.proto",
            "foxglove/Pose.proto",
            "foxglove/Vector2.proto",
            "foxglove/Vector3.proto",
            "foxglove/Quaternion.proto",
            "google/protobuf/timestamp.proto",
        ] {
            assert!(names.iter().any(|n| n == import), "{import}: {names:?}");
        }
    }

    #[test]
    fn json_names_are_lower_camel_case() {
        assert_eq!(json_name("column_count"), "columnCount");
        assert_eq!(json_name("frame_id"), "frameId");
        assert_eq!(json_name("x"), "x");
    }

    #[test]
    fn a_grid_carries_its_strides_and_little_endian_cells() {
        let values = [1.5f32, -2.0, 3.25, 0.0, 7.0, 8.0];
        let bytes = encode_grid(&GridMessage {
            stamp_ns: 1_700_000_000_250_000_000,
            frame_id: "odom",
            world_from_grid: Transform::IDENTITY,
            columns: 3,
            cell_size_m: 0.25,
            field_name: "cost",
            values: &values,
        });
        let f = fields(&bytes);
        let get = |n: u32| f.iter().find(|(k, _)| *k == n).unwrap().1;
        assert_eq!(text(&get(2)), "odom");
        assert_eq!(get(4), WireValue::Fixed32(3));
        assert_eq!(get(6), WireValue::Fixed32(12));
        assert_eq!(get(7), WireValue::Fixed32(4));
        let WireValue::Bytes(stamp) = get(1) else {
            panic!()
        };
        assert_eq!(
            fields(stamp),
            [
                (1, WireValue::Varint(1_700_000_000)),
                (2, WireValue::Varint(250_000_000))
            ]
        );
        let WireValue::Bytes(data) = get(9) else {
            panic!()
        };
        assert_eq!(data.len(), 24);
        assert_eq!(&data[8..12], &3.25f32.to_le_bytes());
    }
}
