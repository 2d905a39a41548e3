//! The host tensor of the CPU reference: a `[batch][channel][row][col]` array and its shape.

use crate::mdp::Real;

/// The four extents of a batched feature map, `[batch][channel][row][col]`.
///
/// Parameters use the same type: a conv weight is `[out][in][kh][kw]`, a per-channel
/// vector (bias, BN scale) is `[1][C][1][1]`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub struct Shape4 {
    pub batch: usize,
    pub channels: usize,
    pub height: usize,
    pub width: usize,
}

impl Shape4 {
    pub fn new(batch: usize, channels: usize, height: usize, width: usize) -> Self {
        Self {
            batch,
            channels,
            height,
            width,
        }
    }

    /// A per-channel vector `[1][C][1][1]`.
    pub fn vector(channels: usize) -> Self {
        Self::new(1, channels, 1, 1)
    }

    /// Number of values.
    pub fn len(&self) -> usize {
        self.batch * self.channels * self.height * self.width
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Cells of one channel plane (`height × width`).
    pub fn plane(&self) -> usize {
        self.height * self.width
    }

    /// The same shape with another channel count.
    pub fn with_channels(self, channels: usize) -> Self {
        Self { channels, ..self }
    }

    /// The same shape with another spatial size.
    pub fn with_size(self, height: usize, width: usize) -> Self {
        Self {
            height,
            width,
            ..self
        }
    }
}

impl std::fmt::Display for Shape4 {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "[{}, {}, {}, {}]",
            self.batch, self.channels, self.height, self.width
        )
    }
}

/// A tensor in host memory, row-major in the order of [`Shape4`].
#[derive(Clone, Debug, PartialEq)]
pub struct HostTensor<T> {
    pub shape: Shape4,
    pub data: Vec<T>,
}

impl<T: Real> HostTensor<T> {
    /// All zeros.
    pub fn zeros(shape: Shape4) -> Self {
        Self {
            shape,
            data: vec![T::zero(); shape.len()],
        }
    }

    /// One channel plane of one batch item.
    pub fn plane(&self, batch: usize, channel: usize) -> &[T] {
        let p = self.shape.plane();
        let start = (batch * self.shape.channels + channel) * p;
        &self.data[start..start + p]
    }
}
