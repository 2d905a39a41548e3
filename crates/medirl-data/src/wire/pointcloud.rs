//! Point clouds off the wire: `sensor_msgs/msg/PointCloud2` (CDR) and `foxglove.PointCloud`
//! (protobuf). The layout always comes from the message's own field list, so any field
//! order, extra fields, padded point steps, organised clouds and either byte order decode.

use crate::error::DecodeError;
use crate::pose::Transform;
use crate::wire::cdr::{read_header, CdrReader};
use crate::wire::protobuf::{FieldIter, WireValue};

/// The numeric type of one field of a point.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NumericType {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl NumericType {
    /// Size in bytes.
    pub fn size(self) -> usize {
        match self {
            NumericType::I8 | NumericType::U8 => 1,
            NumericType::I16 | NumericType::U16 => 2,
            NumericType::I32 | NumericType::U32 | NumericType::F32 => 4,
            NumericType::F64 => 8,
        }
    }

    /// From `sensor_msgs/PointField` datatype codes (INT8 = 1 … FLOAT64 = 8).
    pub fn from_ros(code: u8) -> Option<Self> {
        Some(match code {
            1 => NumericType::I8,
            2 => NumericType::U8,
            3 => NumericType::I16,
            4 => NumericType::U16,
            5 => NumericType::I32,
            6 => NumericType::U32,
            7 => NumericType::F32,
            8 => NumericType::F64,
            _ => return None,
        })
    }

    /// From `foxglove.PackedElementField.NumericType` (UINT8 = 1, INT8 = 2, … FLOAT64 = 8).
    pub fn from_foxglove(code: u64) -> Option<Self> {
        Some(match code {
            1 => NumericType::U8,
            2 => NumericType::I8,
            3 => NumericType::U16,
            4 => NumericType::I16,
            5 => NumericType::U32,
            6 => NumericType::I32,
            7 => NumericType::F32,
            8 => NumericType::F64,
            _ => return None,
        })
    }

    /// Reads one value at the start of `b` (which holds at least `size()` bytes).
    #[inline]
    fn read(self, b: &[u8], big_endian: bool) -> f64 {
        macro_rules! get {
            ($t:ty, $n:expr) => {{
                let mut a = [0u8; $n];
                a.copy_from_slice(&b[..$n]);
                if big_endian {
                    <$t>::from_be_bytes(a) as f64
                } else {
                    <$t>::from_le_bytes(a) as f64
                }
            }};
        }
        match self {
            NumericType::I8 => b[0] as i8 as f64,
            NumericType::U8 => b[0] as f64,
            NumericType::I16 => get!(i16, 2),
            NumericType::U16 => get!(u16, 2),
            NumericType::I32 => get!(i32, 4),
            NumericType::U32 => get!(u32, 4),
            NumericType::F32 => get!(f32, 4),
            NumericType::F64 => get!(f64, 8),
        }
    }
}

/// One named field of a point, as the message declares it.
#[derive(Clone, Debug, PartialEq)]
pub struct PointField {
    pub name: String,
    pub offset: usize,
    pub datatype: NumericType,
}

/// Where x, y, z and the optional per-point time and intensity sit inside each point.
#[derive(Clone, Debug, PartialEq)]
pub struct PointLayout {
    x: PointField,
    y: PointField,
    z: PointField,
    time: Option<PointField>,
    intensity: Option<PointField>,
    point_step: usize,
    big_endian: bool,
}

/// Names a per-point time field may have (Velodyne/ROS `time`, Ouster `t`, Hesai `timestamp`).
const TIME_FIELDS: [&str; 4] = ["time", "t", "timestamp", "time_stamp"];

/// Names the return strength may have (Velodyne, Hesai, PCL `intensity`; Livox `reflectivity`).
const INTENSITY_FIELDS: [&str; 2] = ["intensity", "reflectivity"];

impl PointLayout {
    /// Builds the layout from a message's fields; x, y and z are required.
    pub fn new(
        fields: &[PointField],
        point_step: usize,
        big_endian: bool,
    ) -> Result<Self, DecodeError> {
        let find = |name: &'static str| {
            fields
                .iter()
                .find(|f| f.name == name)
                .cloned()
                .ok_or(DecodeError::MissingField(name))
        };
        let x = find("x")?;
        let y = find("y")?;
        let z = find("z")?;
        let time = TIME_FIELDS
            .iter()
            .find_map(|&n| fields.iter().find(|f| f.name == n).cloned());
        let fields_end = [Some(&x), Some(&y), Some(&z), time.as_ref()]
            .into_iter()
            .flatten()
            .map(|f| f.offset + f.datatype.size())
            .max()
            .unwrap_or(0);
        if point_step < fields_end {
            return Err(DecodeError::PointStepTooSmall {
                point_step,
                fields_end,
            });
        }
        // Intensity is optional: one that does not fit inside the point is not read.
        let intensity = INTENSITY_FIELDS
            .iter()
            .find_map(|&n| fields.iter().find(|f| f.name == n).cloned())
            .filter(|f| f.offset + f.datatype.size() <= point_step);
        Ok(Self {
            x,
            y,
            z,
            time,
            intensity,
            point_step,
            big_endian,
        })
    }
}

/// A decoded cloud: points in the sensor frame, ready for the static map.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Cloud {
    /// Acquisition time of the cloud (header stamp), ns since the epoch.
    pub stamp_ns: i64,
    pub frame_id: String,
    /// `[x, y, z, time offset s]`; the offset is 0 when the cloud has no time field.
    pub points: Vec<[f32; 4]>,
    /// Points skipped because a coordinate was NaN or infinite (organised clouds pad with NaN).
    pub non_finite: u64,
    /// Each point's return strength (the message's `intensity` field, in its own units;
    /// a non-finite value reads as 0), or empty when the cloud has no such field.
    pub intensity: Vec<f32>,
}

/// Reads every point of `data` laid out by `layout` into `cloud`, skipping non-finite ones.
/// `rows` × `columns` points; row `r` starts at `r · row_step`.
fn decode_points(
    layout: &PointLayout,
    data: &[u8],
    rows: usize,
    columns: usize,
    row_step: usize,
    cloud: &mut Cloud,
) -> Result<(), DecodeError> {
    if rows == 0 || columns == 0 {
        return Ok(());
    }
    check_point_data(data.len(), rows, columns, row_step, layout.point_step)?;
    let stamp_s = cloud.stamp_ns as f64 * 1e-9;
    cloud.points.reserve(rows * columns);
    if layout.intensity.is_some() {
        cloud.intensity.reserve(rows * columns);
    }
    let be = layout.big_endian;
    let f32_le = |f: &PointField| (f.datatype == NumericType::F32 && !be).then_some(f.offset);
    // The common case (little-endian f32 coordinates) reads them without the type switch.
    let fast = match (f32_le(&layout.x), f32_le(&layout.y), f32_le(&layout.z)) {
        (Some(x), Some(y), Some(z)) => Some((x, y, z)),
        _ => None,
    };
    for row in 0..rows {
        let row_data = &data[row * row_step..];
        for point in row_data.chunks_exact(layout.point_step).take(columns) {
            let (x, y, z) = match fast {
                Some((ox, oy, oz)) => (
                    f64::from(read_f32_le(point, ox)),
                    f64::from(read_f32_le(point, oy)),
                    f64::from(read_f32_le(point, oz)),
                ),
                None => (
                    layout.x.datatype.read(&point[layout.x.offset..], be),
                    layout.y.datatype.read(&point[layout.y.offset..], be),
                    layout.z.datatype.read(&point[layout.z.offset..], be),
                ),
            };
            if !(x.is_finite() && y.is_finite() && z.is_finite()) {
                cloud.non_finite += 1;
                continue;
            }
            let offset_s = match &layout.time {
                None => 0.0,
                Some(f) => time_offset_s(f, point, be, stamp_s),
            };
            cloud
                .points
                .push([x as f32, y as f32, z as f32, offset_s as f32]);
            if let Some(f) = &layout.intensity {
                let v = f.datatype.read(&point[f.offset..], be) as f32;
                cloud.intensity.push(if v.is_finite() { v } else { 0.0 });
            }
        }
    }
    Ok(())
}

#[inline]
fn read_f32_le(point: &[u8], offset: usize) -> f32 {
    let mut b = [0u8; 4];
    b.copy_from_slice(&point[offset..offset + 4]);
    f32::from_le_bytes(b)
}

/// Per-point time relative to the cloud stamp, in seconds. Float fields hold seconds,
/// either relative (Velodyne `time`) or absolute (Hesai `timestamp`, told apart by size);
/// integer fields hold nanoseconds relative to the stamp (Ouster `t`).
fn time_offset_s(field: &PointField, point: &[u8], be: bool, stamp_s: f64) -> f64 {
    let v = field.datatype.read(&point[field.offset..], be);
    let offset = match field.datatype {
        NumericType::F32 | NumericType::F64 if v.abs() > 1e8 => v - stamp_s,
        NumericType::F32 | NumericType::F64 => v,
        _ => v * 1e-9,
    };
    if offset.is_finite() {
        offset
    } else {
        0.0
    }
}

/// A CDR `sensor_msgs/msg/PointCloud2` with its header and field table read and its point
/// data left in place: for reading fields the static map does not need (ring, intensity).
#[derive(Clone, Debug)]
pub struct PointCloud2<'a> {
    pub stamp_ns: i64,
    pub frame_id: String,
    pub height: usize,
    pub width: usize,
    /// The fields with a known datatype and a count of at least one.
    pub fields: Vec<PointField>,
    /// Every field name the message declares, in order, readable or not.
    pub declared_fields: Vec<String>,
    pub big_endian: bool,
    pub point_step: usize,
    pub row_step: usize,
    pub data: &'a [u8],
}

impl PointCloud2<'_> {
    /// The field called `name`.
    pub fn field(&self, name: &str) -> Option<&PointField> {
        self.fields.iter().find(|f| f.name == name)
    }

    /// Each point's bytes (`point_step` of them), row by row; `height × width` of them
    /// once [`PointCloud2::check_data`] has passed.
    pub fn points(&self) -> impl Iterator<Item = &[u8]> + '_ {
        (0..self.height).flat_map(move |row| {
            self.data[(row * self.row_step).min(self.data.len())..]
                .chunks_exact(self.point_step.max(1))
                .take(self.width)
        })
    }

    /// `field` of one point from [`PointCloud2::points`]; None where the field does not
    /// fit inside the point.
    pub fn value(&self, point: &[u8], field: &PointField) -> Option<f64> {
        let bytes = point.get(field.offset..field.offset + field.datatype.size())?;
        Some(field.datatype.read(bytes, self.big_endian))
    }

    /// Whether the data holds `height × width` points of `point_step` bytes, each with
    /// room for every readable field.
    pub fn check_data(&self) -> Result<(), DecodeError> {
        if self.height == 0 || self.width == 0 {
            return Ok(());
        }
        let fields_end = self
            .fields
            .iter()
            .map(|f| f.offset + f.datatype.size())
            .max()
            .unwrap_or(1);
        if self.point_step < fields_end {
            return Err(DecodeError::PointStepTooSmall {
                point_step: self.point_step,
                fields_end,
            });
        }
        let len = self.data.len();
        check_point_data(len, self.height, self.width, self.row_step, self.point_step)
    }
}

/// Whether `len` bytes hold `rows` (≥ 1) rows of `columns` (≥ 1) points of `point_step`
/// bytes, rows starting every `row_step` bytes.
fn check_point_data(
    len: usize,
    rows: usize,
    columns: usize,
    row_step: usize,
    point_step: usize,
) -> Result<(), DecodeError> {
    let needed = (rows - 1)
        .checked_mul(row_step)
        .and_then(|v| v.checked_add(columns.checked_mul(point_step)?))
        .unwrap_or(usize::MAX);
    if needed > len || (rows > 1 && row_step < columns * point_step) {
        return Err(DecodeError::DataTooShort { len, needed });
    }
    Ok(())
}

/// Reads a CDR `sensor_msgs/msg/PointCloud2`'s header and field table.
pub fn parse_point_cloud2(message: &[u8]) -> Result<PointCloud2<'_>, DecodeError> {
    let mut r = CdrReader::new(message)?;
    let header = read_header(&mut r)?;
    let height = r.u32()? as usize;
    let width = r.u32()? as usize;
    // Each PointField takes at least 4 (name) + 4 + 1 + 4 bytes.
    let field_count = r.sequence_len(13)?;
    let mut fields = Vec::with_capacity(field_count);
    let mut declared_fields = Vec::with_capacity(field_count);
    for _ in 0..field_count {
        let name = r.string()?;
        let offset = r.u32()? as usize;
        let code = r.u8()?;
        let count = r.u32()?;
        declared_fields.push(name.clone());
        let datatype = NumericType::from_ros(code).ok_or_else(|| DecodeError::BadField {
            field: name.clone(),
            problem: format!("unknown PointField datatype {code}"),
        });
        match datatype {
            Ok(datatype) if count >= 1 => fields.push(PointField {
                name,
                offset,
                datatype,
            }),
            // Fields we do not read may be exotic; only x/y/z/time must decode.
            _ if !["x", "y", "z"].contains(&name.as_str()) => {}
            Ok(_) => {
                return Err(DecodeError::BadField {
                    field: name,
                    problem: "count 0".into(),
                })
            }
            Err(e) => return Err(e),
        }
    }
    let big_endian = r.bool()?;
    let point_step = r.u32()? as usize;
    let row_step = r.u32()? as usize;
    let data = r.byte_sequence()?;
    Ok(PointCloud2 {
        stamp_ns: header.stamp_ns,
        frame_id: header.frame_id,
        height,
        width,
        fields,
        declared_fields,
        big_endian,
        point_step,
        row_step,
        data,
    })
}

/// Decodes a CDR `sensor_msgs/msg/PointCloud2`.
pub fn decode_point_cloud2(message: &[u8]) -> Result<Cloud, DecodeError> {
    let message = parse_point_cloud2(message)?;
    let layout = PointLayout::new(&message.fields, message.point_step, message.big_endian)?;
    let mut cloud = Cloud {
        stamp_ns: message.stamp_ns,
        frame_id: message.frame_id,
        ..Cloud::default()
    };
    decode_points(
        &layout,
        message.data,
        message.height,
        message.width,
        message.row_step,
        &mut cloud,
    )?;
    Ok(cloud)
}

/// Decodes a protobuf `foxglove.PointCloud`; its `pose` (the cloud origin in `frame_id`)
/// is applied, so points come out in `frame_id`.
pub fn decode_foxglove_point_cloud(message: &[u8]) -> Result<Cloud, DecodeError> {
    let mut stamp_ns = 0i64;
    let mut frame_id = String::new();
    let mut pose = Transform::IDENTITY;
    let mut point_stride = 0usize;
    let mut fields = Vec::new();
    let mut data: &[u8] = &[];
    for item in FieldIter::new(message) {
        match item? {
            (1, WireValue::Bytes(b)) => {
                stamp_ns = crate::wire::pose_msgs::decode_proto_timestamp(b)?
            }
            (2, WireValue::Bytes(b)) => frame_id = String::from_utf8_lossy(b).into_owned(),
            (3, WireValue::Bytes(b)) => pose = crate::wire::pose_msgs::decode_proto_pose(b)?,
            (4, v) => point_stride = v.as_u64() as usize,
            (5, WireValue::Bytes(b)) => {
                let mut name = String::new();
                let mut offset = 0usize;
                let mut code = 0u64;
                for f in FieldIter::new(b) {
                    match f? {
                        (1, WireValue::Bytes(n)) => name = String::from_utf8_lossy(n).into_owned(),
                        (2, v) => offset = v.as_u64() as usize,
                        (3, v) => code = v.as_u64(),
                        _ => {}
                    }
                }
                if let Some(datatype) = NumericType::from_foxglove(code) {
                    fields.push(PointField {
                        name,
                        offset,
                        datatype,
                    });
                } else if ["x", "y", "z"].contains(&name.as_str()) {
                    return Err(DecodeError::BadField {
                        field: name,
                        problem: format!("unknown numeric type {code}"),
                    });
                }
            }
            (6, WireValue::Bytes(b)) => data = b,
            _ => {}
        }
    }
    let layout = PointLayout::new(&fields, point_stride, false)?;
    if point_stride == 0 {
        return Err(DecodeError::PointStepTooSmall {
            point_step: 0,
            fields_end: 1,
        });
    }
    let mut cloud = Cloud {
        stamp_ns,
        frame_id,
        ..Cloud::default()
    };
    let columns = data.len() / point_stride;
    decode_points(&layout, data, 1, columns, point_stride, &mut cloud)?;
    if pose != Transform::IDENTITY {
        for p in &mut cloud.points {
            let q = pose.apply([f64::from(p[0]), f64::from(p[1]), f64::from(p[2])]);
            p[0] = q[0] as f32;
            p[1] = q[1] as f32;
            p[2] = q[2] as f32;
        }
    }
    Ok(cloud)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn field(name: &str, offset: usize, datatype: NumericType) -> PointField {
        PointField {
            name: name.into(),
            offset,
            datatype,
        }
    }

    /// The field table gives the fields the static map skips (ring, intensity) in any
    /// layout: shuffled order, padding, organised rows padded with NaN, big-endian.
    #[test]
    fn a_parsed_cloud_reads_ring_and_intensity_in_any_layout() {
        use crate::testlog::{encode_point_cloud2, CloudLayout};
        let points: Vec<[f32; 4]> = (0..45)
            .map(|i| [i as f32, -(i as f32), 0.5 * i as f32, 0.001 * i as f32])
            .collect();
        let layout = CloudLayout {
            field_order: vec!["time", "ring", "x", "intensity", "z", "y"],
            padding: 5,
            organised_width: Some(16),
            big_endian: true,
        };
        let message = encode_point_cloud2(7, "lidar", &points, &layout);
        let cloud = parse_point_cloud2(&message).unwrap();
        cloud.check_data().unwrap();
        assert_eq!((cloud.height, cloud.width, cloud.point_step), (3, 16, 27));
        let [x, z, ring, intensity] =
            ["x", "z", "ring", "intensity"].map(|n| cloud.field(n).unwrap());
        let read: Vec<[f64; 4]> = cloud
            .points()
            .map(|p| [x, z, ring, intensity].map(|f| cloud.value(p, f).unwrap()))
            .collect();
        assert_eq!(read.len(), 48);
        for (slot, r) in read.iter().enumerate() {
            assert_eq!(r[2], (slot % 32) as f64, "ring of point {slot}");
            assert_eq!(r[3], 100.0);
            match points.get(slot) {
                Some(p) => assert_eq!([r[0], r[1]], [p[0] as f64, p[2] as f64]),
                None => assert!(r[0].is_nan(), "organised padding is NaN"),
            }
        }
        // The decoder keeps each finite point's intensity beside it (organised padding skipped).
        let decoded = decode_point_cloud2(&message).unwrap();
        assert_eq!(decoded.points.len(), 45);
        assert_eq!(decoded.intensity, vec![100.0; 45]);
        let mut no_step = cloud.clone();
        no_step.point_step = 0;
        assert!(matches!(
            no_step.check_data(),
            Err(DecodeError::PointStepTooSmall { .. })
        ));
        let mut truncated = cloud.clone();
        truncated.data = &cloud.data[..cloud.data.len() - 1];
        assert!(matches!(
            truncated.check_data(),
            Err(DecodeError::DataTooShort { .. })
        ));
    }

    #[test]
    fn missing_z_is_named() {
        let fields = [
            field("x", 0, NumericType::F32),
            field("y", 4, NumericType::F32),
        ];
        assert_eq!(
            PointLayout::new(&fields, 12, false),
            Err(DecodeError::MissingField("z"))
        );
    }

    #[test]
    fn point_step_smaller_than_fields_is_refused() {
        let fields = [
            field("x", 0, NumericType::F32),
            field("y", 4, NumericType::F32),
            field("z", 8, NumericType::F32),
        ];
        assert_eq!(
            PointLayout::new(&fields, 10, false),
            Err(DecodeError::PointStepTooSmall {
                point_step: 10,
                fields_end: 12
            })
        );
    }

    #[test]
    fn an_empty_organised_cloud_with_a_large_row_step_is_empty_not_a_panic() {
        let fields = [
            field("x", 0, NumericType::F32),
            field("y", 4, NumericType::F32),
            field("z", 8, NumericType::F32),
        ];
        let layout = PointLayout::new(&fields, 12, false).unwrap();
        let mut cloud = Cloud::default();
        decode_points(&layout, &[], 5, 0, 1000, &mut cloud).unwrap();
        assert!(cloud.points.is_empty());
    }

    #[test]
    fn intensity_is_read_when_declared_and_fits_and_left_empty_otherwise() {
        let mut fields = vec![
            field("x", 0, NumericType::F32),
            field("y", 4, NumericType::F32),
            field("z", 8, NumericType::F32),
            field("intensity", 12, NumericType::U8),
        ];
        let mut data = Vec::new();
        for (i, v) in [(1.0f32, 7u8), (f32::NAN, 9), (2.0, 200)] {
            for c in [i, 0.0, 0.0] {
                data.extend_from_slice(&c.to_le_bytes());
            }
            data.push(v);
        }
        let decode = |fields: &[PointField], step: usize| {
            let layout = PointLayout::new(fields, step, false).unwrap();
            let mut cloud = Cloud::default();
            decode_points(&layout, &data, 1, 3, 13 * 3, &mut cloud).unwrap();
            cloud
        };
        let cloud = decode(&fields, 13);
        assert_eq!(cloud.points.len(), 2, "the NaN point is skipped");
        assert_eq!(cloud.intensity, vec![7.0, 200.0]);
        // Beyond the point step (a malformed field table): not read, the points still are.
        fields[3].offset = 13;
        let cloud = decode(&fields, 13);
        assert_eq!((cloud.points.len(), cloud.intensity.len()), (2, 0));
        fields.pop();
        assert!(decode(&fields, 13).intensity.is_empty());
    }

    #[test]
    fn big_endian_values_are_read_big_endian() {
        let fields = [
            field("z", 0, NumericType::F64),
            field("x", 8, NumericType::I16),
            field("y", 10, NumericType::U8),
        ];
        let layout = PointLayout::new(&fields, 12, true).unwrap();
        let mut data = Vec::new();
        data.extend_from_slice(&(-1.5f64).to_be_bytes());
        data.extend_from_slice(&(-3i16).to_be_bytes());
        data.extend_from_slice(&[200, 0]);
        let mut cloud = Cloud::default();
        decode_points(&layout, &data, 1, 1, 12, &mut cloud).unwrap();
        assert_eq!(cloud.points, vec![[-3.0, 200.0, -1.5, 0.0]]);
    }
}
