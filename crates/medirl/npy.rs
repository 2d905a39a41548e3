//! Reading user maps from `.npy` and writing results as `.npy` (float32, C order).

use crate::input_bail;
use crate::input_error::input;
use anyhow::{Context, Result};
use npyz::{DType, NpyFile, Order, TypeChar, WriterBuilder};
use std::io::Write;
use std::path::Path;

/// An array read from disk: its shape and values as f64, in C (row-major) order.
pub struct Array {
    pub shape: Vec<usize>,
    pub data: Vec<f64>,
}

/// Reads a float32 or float64 `.npy` of any rank; Fortran-ordered files are reordered.
pub fn read_float_array(path: &Path) -> Result<Array> {
    let name = path.display();
    let bytes = std::fs::read(path).map_err(input(format!("{name}: cannot read")))?;
    let npy = NpyFile::new(&bytes[..]).map_err(input(format!("{name}: not a valid .npy file")))?;
    let shape: Vec<usize> = npy.shape().iter().map(|&d| d as usize).collect();
    let order = npy.order();
    let data: Vec<f64> = match npy.dtype() {
        DType::Plain(ty) if ty.type_char() == TypeChar::Float && ty.size_field() == 4 => npy
            .into_vec::<f32>()
            .map_err(input(format!("{name}: truncated or unreadable data")))?
            .into_iter()
            .map(f64::from)
            .collect(),
        DType::Plain(ty) if ty.type_char() == TypeChar::Float && ty.size_field() == 8 => npy
            .into_vec::<f64>()
            .map_err(input(format!("{name}: truncated or unreadable data")))?,
        other => input_bail!(
            "{name}: dtype {} is not supported (use float32 or float64)",
            other.descr()
        ),
    };
    let data = match order {
        Order::C => data,
        Order::Fortran => fortran_to_c(&shape, &data),
    };
    Ok(Array { shape, data })
}

fn fortran_to_c(shape: &[usize], data: &[f64]) -> Vec<f64> {
    let n = data.len();
    let mut out = vec![0.0; n];
    let mut index = vec![0usize; shape.len()];
    for value in out.iter_mut() {
        // Fortran offset of the current C-order multi-index.
        let mut offset = 0;
        let mut stride = 1;
        for (i, &d) in index.iter().zip(shape) {
            offset += i * stride;
            stride *= d;
        }
        *value = data[offset];
        for axis in (0..shape.len()).rev() {
            index[axis] += 1;
            if index[axis] < shape[axis] {
                break;
            }
            index[axis] = 0;
        }
    }
    out
}

/// Writes a float32 C-order `.npy` of the given shape into `writer`.
pub fn write_f32<W: Write>(writer: W, shape: &[usize], data: &[f32]) -> Result<()> {
    let dims: Vec<u64> = shape.iter().map(|&d| d as u64).collect();
    let mut out = npyz::WriteOptions::new()
        .default_dtype()
        .shape(&dims)
        .writer(writer)
        .begin_nd()
        .context("writing .npy header")?;
    out.extend(data.iter().copied())
        .context("writing .npy data")?;
    out.finish().context("finishing .npy file")?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fortran_order_is_transposed() {
        // 2×3 array [[0,1,2],[3,4,5]] stored column-major.
        let f = [0.0, 3.0, 1.0, 4.0, 2.0, 5.0];
        assert_eq!(
            fortran_to_c(&[2, 3], &f),
            vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0]
        );
    }
}
