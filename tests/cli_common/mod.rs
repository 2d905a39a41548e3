//! Helpers the `medirl` command-line tests share: the binary, and `.npy` in and out.

#![allow(dead_code)]

use npyz::{NpyFile, WriterBuilder};
use std::path::Path;
use std::process::Command;

/// The `medirl` binary, with Mesa's runtime-directory warning silenced.
pub fn medirl() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_medirl"));
    c.env("XDG_RUNTIME_DIR", std::env::temp_dir());
    c
}

/// Writes `data` as a C-order `.npy` of `shape`.
pub fn write_npy<T: npyz::Serialize + npyz::AutoSerialize + Copy>(
    path: &Path,
    shape: &[u64],
    data: &[T],
) {
    let mut f = std::fs::File::create(path).unwrap();
    let mut w = npyz::WriteOptions::new()
        .default_dtype()
        .shape(shape)
        .writer(&mut f)
        .begin_nd()
        .unwrap();
    w.extend(data.iter().copied()).unwrap();
    w.finish().unwrap();
}

/// Reads an f32 `.npy`: (shape, values).
pub fn read_npy(path: &Path) -> (Vec<u64>, Vec<f32>) {
    let bytes = std::fs::read(path).unwrap();
    let npy = NpyFile::new(&bytes[..]).unwrap();
    let shape = npy.shape().to_vec();
    (shape, npy.into_vec::<f32>().unwrap())
}
