//! A minimal protobuf wire-format reader (and writer, for tests), enough for the
//! Foxglove schemas: varints, fixed32/fixed64 and length-delimited fields.

use crate::error::DecodeError;

/// One field's value as it appears on the wire.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum WireValue<'a> {
    Varint(u64),
    Fixed64(u64),
    Bytes(&'a [u8]),
    Fixed32(u32),
}

/// Iterates over the `(field number, value)` pairs of one message.
pub struct FieldIter<'a> {
    data: &'a [u8],
    position: usize,
}

impl<'a> FieldIter<'a> {
    pub fn new(data: &'a [u8]) -> Self {
        Self { data, position: 0 }
    }

    fn varint(&mut self) -> Result<u64, DecodeError> {
        let mut value = 0u64;
        for shift in (0..64).step_by(7) {
            let byte = *self.data.get(self.position).ok_or_else(|| {
                DecodeError::Protobuf(format!("varint truncated at byte {}", self.position))
            })?;
            self.position += 1;
            value |= u64::from(byte & 0x7f) << shift;
            if byte & 0x80 == 0 {
                return Ok(value);
            }
        }
        Err(DecodeError::Protobuf(format!(
            "varint longer than 10 bytes at byte {}",
            self.position
        )))
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], DecodeError> {
        match self
            .position
            .checked_add(n)
            .filter(|&e| e <= self.data.len())
        {
            Some(end) => {
                let s = &self.data[self.position..end];
                self.position = end;
                Ok(s)
            }
            None => Err(DecodeError::Protobuf(format!(
                "field of {n} bytes at byte {} runs past the {}-byte message",
                self.position,
                self.data.len()
            ))),
        }
    }

    fn next_field(&mut self) -> Result<(u32, WireValue<'a>), DecodeError> {
        let key = self.varint()?;
        let number = (key >> 3) as u32;
        let value = match key & 7 {
            0 => WireValue::Varint(self.varint()?),
            1 => WireValue::Fixed64(u64::from_le_bytes(
                self.take(8)?.try_into().unwrap_or([0; 8]),
            )),
            2 => {
                let len = usize::try_from(self.varint()?).unwrap_or(usize::MAX);
                WireValue::Bytes(self.take(len)?)
            }
            5 => WireValue::Fixed32(u32::from_le_bytes(
                self.take(4)?.try_into().unwrap_or([0; 4]),
            )),
            other => {
                return Err(DecodeError::Protobuf(format!(
                    "unsupported wire type {other} for field {number}"
                )))
            }
        };
        Ok((number, value))
    }
}

impl<'a> Iterator for FieldIter<'a> {
    type Item = Result<(u32, WireValue<'a>), DecodeError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.position >= self.data.len() {
            return None;
        }
        let item = self.next_field();
        if item.is_err() {
            // Stop after the first error: the rest of the message cannot be framed.
            self.position = self.data.len();
        }
        Some(item)
    }
}

impl WireValue<'_> {
    /// The value as a double (fixed64), as Foxglove's `double` fields are written.
    pub fn as_f64(&self) -> f64 {
        match *self {
            WireValue::Fixed64(bits) => f64::from_bits(bits),
            WireValue::Fixed32(bits) => f64::from(f32::from_bits(bits)),
            WireValue::Varint(v) => v as f64,
            WireValue::Bytes(_) => f64::NAN,
        }
    }

    /// The value as an unsigned integer (varint or fixed).
    pub fn as_u64(&self) -> u64 {
        match *self {
            WireValue::Varint(v) | WireValue::Fixed64(v) => v,
            WireValue::Fixed32(v) => u64::from(v),
            WireValue::Bytes(_) => 0,
        }
    }
}

/// Builds protobuf messages, for the test-log builder.
#[derive(Default)]
pub struct ProtoWriter {
    data: Vec<u8>,
}

impl ProtoWriter {
    fn varint(&mut self, mut v: u64) {
        loop {
            let byte = (v & 0x7f) as u8;
            v >>= 7;
            if v == 0 {
                self.data.push(byte);
                return;
            }
            self.data.push(byte | 0x80);
        }
    }

    pub fn varint_field(&mut self, number: u32, v: u64) {
        self.varint(u64::from(number) << 3);
        self.varint(v);
    }

    pub fn double_field(&mut self, number: u32, v: f64) {
        self.varint((u64::from(number) << 3) | 1);
        self.data.extend_from_slice(&v.to_le_bytes());
    }

    pub fn fixed32_field(&mut self, number: u32, v: u32) {
        self.varint((u64::from(number) << 3) | 5);
        self.data.extend_from_slice(&v.to_le_bytes());
    }

    pub fn bytes_field(&mut self, number: u32, bytes: &[u8]) {
        self.varint((u64::from(number) << 3) | 2);
        self.varint(bytes.len() as u64);
        self.data.extend_from_slice(bytes);
    }

    pub fn finish(self) -> Vec<u8> {
        self.data
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fields_round_trip() {
        let mut w = ProtoWriter::default();
        w.varint_field(1, 300);
        w.double_field(2, -1.25);
        w.fixed32_field(4, 22);
        w.bytes_field(6, b"abc");
        let bytes = w.finish();
        let fields: Vec<_> = FieldIter::new(&bytes).collect::<Result<_, _>>().unwrap();
        assert_eq!(fields[0], (1, WireValue::Varint(300)));
        assert_eq!(fields[1].1.as_f64(), -1.25);
        assert_eq!(fields[2], (4, WireValue::Fixed32(22)));
        assert_eq!(fields[3], (6, WireValue::Bytes(b"abc")));
    }

    #[test]
    fn overlong_length_is_an_error() {
        let bytes = [0x32, 0x7f, 1, 2];
        let err = FieldIter::new(&bytes).next().unwrap().unwrap_err();
        assert!(matches!(err, DecodeError::Protobuf(_)));
    }
}
