//! A small reader for OMG CDR, the ROS 2 wire format: a 4-byte encapsulation header, then
//! primitives aligned to their size relative to the end of that header.

use crate::error::DecodeError;

/// Reads primitives from one CDR-encoded message, little- or big-endian as its header says.
pub struct CdrReader<'a> {
    data: &'a [u8],
    position: usize,
    little_endian: bool,
}

/// Bytes of the encapsulation header; alignment counts from its end.
const HEADER_LEN: usize = 4;

impl<'a> CdrReader<'a> {
    /// Starts reading after the encapsulation header, which must be plain CDR (BE or LE).
    pub fn new(data: &'a [u8]) -> Result<Self, DecodeError> {
        if data.len() < HEADER_LEN {
            return Err(DecodeError::Truncated {
                offset: 0,
                needed: HEADER_LEN,
                len: data.len(),
            });
        }
        let kind = u16::from_be_bytes([data[0], data[1]]);
        let little_endian = match kind {
            0x0000 => false,
            0x0001 => true,
            other => return Err(DecodeError::Encapsulation(other)),
        };
        Ok(Self {
            data,
            position: HEADER_LEN,
            little_endian,
        })
    }

    /// Whether the message body is little-endian.
    pub fn little_endian(&self) -> bool {
        self.little_endian
    }

    /// Byte offset of the next read inside the message (header included).
    pub fn position(&self) -> usize {
        self.position
    }

    fn align(&mut self, size: usize) {
        let misalignment = (self.position - HEADER_LEN) % size;
        if misalignment != 0 {
            self.position += size - misalignment;
        }
    }

    /// Takes `n` raw bytes without alignment.
    pub fn bytes(&mut self, n: usize) -> Result<&'a [u8], DecodeError> {
        let end = self
            .position
            .checked_add(n)
            .filter(|&e| e <= self.data.len());
        match end {
            Some(end) => {
                let slice = &self.data[self.position..end];
                self.position = end;
                Ok(slice)
            }
            None => Err(DecodeError::Truncated {
                offset: self.position,
                needed: n,
                len: self.data.len(),
            }),
        }
    }

    fn array<const N: usize>(&mut self) -> Result<[u8; N], DecodeError> {
        self.align(N);
        let bytes = self.bytes(N)?;
        let mut out = [0u8; N];
        out.copy_from_slice(bytes);
        Ok(out)
    }

    pub fn u8(&mut self) -> Result<u8, DecodeError> {
        Ok(self.bytes(1)?[0])
    }

    pub fn bool(&mut self) -> Result<bool, DecodeError> {
        Ok(self.u8()? != 0)
    }

    pub fn u32(&mut self) -> Result<u32, DecodeError> {
        let b = self.array::<4>()?;
        Ok(if self.little_endian {
            u32::from_le_bytes(b)
        } else {
            u32::from_be_bytes(b)
        })
    }

    pub fn i32(&mut self) -> Result<i32, DecodeError> {
        Ok(self.u32()? as i32)
    }

    pub fn f64(&mut self) -> Result<f64, DecodeError> {
        let b = self.array::<8>()?;
        Ok(if self.little_endian {
            f64::from_le_bytes(b)
        } else {
            f64::from_be_bytes(b)
        })
    }

    /// A sequence length, checked against the bytes left so a corrupt length cannot make
    /// the caller allocate gigabytes; `min_element_size` is the smallest element's size.
    pub fn sequence_len(&mut self, min_element_size: usize) -> Result<usize, DecodeError> {
        let len = self.u32()? as usize;
        let left = self.data.len() - self.position;
        if len.saturating_mul(min_element_size.max(1)) > left {
            return Err(DecodeError::Truncated {
                offset: self.position,
                needed: len.saturating_mul(min_element_size.max(1)),
                len: self.data.len(),
            });
        }
        Ok(len)
    }

    /// A CDR string: u32 length including the terminating NUL, then the bytes.
    pub fn string(&mut self) -> Result<String, DecodeError> {
        let len = self.sequence_len(1)?;
        let bytes = self.bytes(len)?;
        let text = bytes.strip_suffix(&[0]).unwrap_or(bytes);
        String::from_utf8(text.to_vec()).map_err(|_| DecodeError::BadField {
            field: "string".into(),
            problem: "not UTF-8".into(),
        })
    }

    /// A `uint8[]` sequence, borrowed.
    pub fn byte_sequence(&mut self) -> Result<&'a [u8], DecodeError> {
        let len = self.sequence_len(1)?;
        self.bytes(len)
    }
}

/// A ROS 2 `std_msgs/Header`: stamp in nanoseconds since the epoch, and the frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Header {
    pub stamp_ns: i64,
    pub frame_id: String,
}

/// Reads a `std_msgs/Header` (`builtin_interfaces/Time` then `frame_id`).
pub fn read_header(reader: &mut CdrReader<'_>) -> Result<Header, DecodeError> {
    let sec = reader.i32()? as i64;
    let nanosec = reader.u32()? as i64;
    let frame_id = reader.string()?;
    Ok(Header {
        stamp_ns: sec * 1_000_000_000 + nanosec,
        frame_id,
    })
}

/// Writes CDR (XCDR1, as ROS 2's rmw layers use): the mirror image of [`CdrReader`]. The
/// simulator's messages and the test-log builder are written with it.
pub struct CdrWriter {
    data: Vec<u8>,
    little_endian: bool,
}

impl CdrWriter {
    /// Starts a message with the CDR_LE or CDR_BE encapsulation header.
    pub fn new(little_endian: bool) -> Self {
        Self::with_capacity(little_endian, 64)
    }

    /// Starts a message with room for `capacity` bytes after the header.
    pub fn with_capacity(little_endian: bool, capacity: usize) -> Self {
        let mut data = Vec::with_capacity(HEADER_LEN + capacity);
        data.extend_from_slice(&[0, u8::from(little_endian), 0, 0]);
        Self {
            data,
            little_endian,
        }
    }

    fn align(&mut self, size: usize) {
        while !(self.data.len() - HEADER_LEN).is_multiple_of(size) {
            self.data.push(0);
        }
    }

    pub fn u8(&mut self, v: u8) {
        self.data.push(v);
    }

    pub fn bool(&mut self, v: bool) {
        self.data.push(u8::from(v));
    }

    pub fn u32(&mut self, v: u32) {
        self.align(4);
        let b = if self.little_endian {
            v.to_le_bytes()
        } else {
            v.to_be_bytes()
        };
        self.data.extend_from_slice(&b);
    }

    pub fn i32(&mut self, v: i32) {
        self.u32(v as u32);
    }

    pub fn f32(&mut self, v: f32) {
        self.u32(v.to_bits());
    }

    pub fn f64(&mut self, v: f64) {
        self.align(8);
        let b = if self.little_endian {
            v.to_le_bytes()
        } else {
            v.to_be_bytes()
        };
        self.data.extend_from_slice(&b);
    }

    pub fn string(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.data.extend_from_slice(s.as_bytes());
        self.data.push(0);
    }

    pub fn byte_sequence(&mut self, bytes: &[u8]) {
        self.u32(bytes.len() as u32);
        self.data.extend_from_slice(bytes);
    }

    pub fn header(&mut self, stamp_ns: i64, frame_id: &str) {
        self.i32(stamp_ns.div_euclid(1_000_000_000) as i32);
        self.u32(stamp_ns.rem_euclid(1_000_000_000) as u32);
        self.string(frame_id);
    }

    pub fn finish(self) -> Vec<u8> {
        self.data
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Byte-exact, so a mistake shared by the writer and the reader cannot hide.
    #[test]
    fn doubles_align_to_eight_after_the_header_and_strings_carry_their_nul() {
        let mut w = CdrWriter::new(true);
        w.u8(1);
        w.f64(2.0);
        let b = w.finish();
        assert_eq!(b.len(), 4 + 8 + 8);
        assert_eq!(&b[12..20], &2.0f64.to_le_bytes());
        let mut w = CdrWriter::new(true);
        w.string("map");
        assert_eq!(w.finish(), [0, 1, 0, 0, 4, 0, 0, 0, b'm', b'a', b'p', 0]);
    }

    #[test]
    fn round_trips_both_byte_orders_with_alignment() {
        for little in [true, false] {
            let mut w = CdrWriter::new(little);
            w.header(1_500_000_000_123, "lidar");
            w.u8(7);
            w.f64(-2.5);
            w.byte_sequence(&[1, 2, 3]);
            let bytes = w.finish();
            let mut r = CdrReader::new(&bytes).unwrap();
            assert_eq!(r.little_endian(), little);
            let h = read_header(&mut r).unwrap();
            assert_eq!(h.stamp_ns, 1_500_000_000_123);
            assert_eq!(h.frame_id, "lidar");
            assert_eq!(r.u8().unwrap(), 7);
            assert_eq!(r.f64().unwrap(), -2.5);
            assert_eq!(r.byte_sequence().unwrap(), &[1, 2, 3]);
        }
    }

    #[test]
    fn f64_is_aligned_to_eight_after_the_header() {
        let mut w = CdrWriter::new(true);
        w.u8(1);
        w.f64(1.0);
        // 4 header + 1 + 7 padding + 8.
        assert_eq!(w.finish().len(), 20);
    }

    #[test]
    fn huge_sequence_length_is_refused_not_allocated() {
        let mut bytes = vec![0, 1, 0, 0];
        bytes.extend_from_slice(&u32::MAX.to_le_bytes());
        let mut r = CdrReader::new(&bytes).unwrap();
        assert!(matches!(
            r.byte_sequence(),
            Err(DecodeError::Truncated { .. })
        ));
    }

    #[test]
    fn unknown_encapsulation_is_named() {
        assert_eq!(
            CdrReader::new(&[0, 7, 0, 0]).err(),
            Some(DecodeError::Encapsulation(7))
        );
    }
}
