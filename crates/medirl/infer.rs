//! `medirl infer`: run trained weights on feature maps and write the reward and cost maps
//! (`.npy`) and a colour picture of each cost map.

use crate::input_bail;
use crate::input_error::input;
use crate::npy::read_float_array;
use crate::output::StagedDir;
use crate::select::BackendKind;
use anyhow::{Context, Result};
use clap::Args;
use medirl_core::nn::weights::{self, Standardisation};
use medirl_core::nn::{LayerBackend, Network, Shape4};
use medirl_core::picture::Image;
use medirl_core::CpuBackend;
use std::path::{Path, PathBuf};

#[derive(Args, Debug)]
pub struct InferArgs {
    /// Trained weights (safetensors with the architecture in its metadata).
    #[arg(long, value_name = "W.safetensors")]
    weights: PathBuf,
    /// Features: float32/float64 .npy of shape [C][H][W] or [N][C][H][W].
    #[arg(long, value_name = "F.npy")]
    features: PathBuf,
    /// Output directory.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// The network layers exist on the CPU reference only so far; gpu and auto use it too.
    #[arg(long, value_enum, default_value_t = BackendKind::Auto)]
    backend: BackendKind,
    /// Replace a non-empty output directory.
    #[arg(long)]
    force: bool,
}

/// Reads a network and the input standardisation it was trained with (if any) from a
/// safetensors file; every problem with the file exits with code 2.
pub fn read_network(path: &Path) -> Result<(Network<CpuBackend>, Option<Standardisation>)> {
    let name = path.display();
    let bytes = std::fs::read(path).map_err(input(format!("{name}: cannot read")))?;
    let network = weights::from_safetensors(&CpuBackend::new(), &bytes).map_err(input(&name))?;
    let standardisation = weights::read_standardisation(&bytes).map_err(input(&name))?;
    if let Some(s) = &standardisation {
        let channels = network.architecture().input_channels;
        if s.mean.len() != channels {
            input_bail!(
                "{name}: the input standardisation has {} channels, the network {channels}",
                s.mean.len()
            );
        }
    }
    Ok((network, standardisation))
}

/// Reads `[C][H][W]` or `[N][C][H][W]` features, refusing non-finite values.
/// Returns the tensor shape and whether the file had a batch axis.
fn read_features(path: &Path) -> Result<(Shape4, Vec<f32>, bool)> {
    let array = read_float_array(path)?;
    let name = path.display();
    let (shape, batched) = match array.shape[..] {
        [c, h, w] => (Shape4::new(1, c, h, w), false),
        [n, c, h, w] => (Shape4::new(n, c, h, w), true),
        _ => input_bail!(
            "{name}: features must be [C][H][W] or [N][C][H][W], got shape {:?}",
            array.shape
        ),
    };
    if shape.is_empty() {
        input_bail!("{name}: features are empty (shape {:?})", array.shape);
    }
    if let Some(i) = array.data.iter().position(|v| !v.is_finite()) {
        let plane = shape.plane();
        let (item, rest) = (i / (shape.channels * plane), i % (shape.channels * plane));
        input_bail!(
            "{name}: value {} at map {item}, channel {}, cell ({}, {}) is not finite",
            array.data[i],
            rest / plane,
            (rest % plane) / shape.width,
            rest % shape.width
        );
    }
    Ok((
        shape,
        array.data.iter().map(|&v| v as f32).collect(),
        batched,
    ))
}

pub fn run(args: InferArgs) -> Result<()> {
    let (mut network, standardisation) = read_network(&args.weights)?;
    let (shape, mut features, batched) = read_features(&args.features)?;
    let expected = network.architecture().input_channels;
    if shape.channels != expected {
        input_bail!(
            "{}: features have {} channels, but {} (architecture {:?}) expects {expected}",
            args.features.display(),
            shape.channels,
            args.weights.display(),
            network.architecture().name
        );
    }
    if args.backend != BackendKind::Cpu {
        eprintln!(
            "note: the network's layers run on the CPU reference backend (the GPU backend has \
             no network layers yet)"
        );
    }
    // Raw features, as `dataset export` writes them: standardised as in training.
    if let Some(s) = &standardisation {
        s.apply(&mut features, shape.plane());
    }
    let out = StagedDir::new(&args.out, args.force)?;
    let cpu = CpuBackend::new();
    let input = cpu.tensor(shape, &features)?;
    let cost_tensor = network.cost(&cpu, input)?;
    let cost = cpu.to_host(&cost_tensor)?;
    let reward: Vec<f32> = cost.iter().map(|c| -c).collect();
    let dims: Vec<usize> = if batched {
        vec![shape.batch, shape.height, shape.width]
    } else {
        vec![shape.height, shape.width]
    };
    out.write_npy("reward.npy", &dims, &reward)?;
    out.write_npy("cost.npy", &dims, &cost)?;
    for (i, map) in cost.chunks(shape.plane()).enumerate() {
        let file = if batched {
            format!("cost_{i:03}.png")
        } else {
            "cost.png".to_string()
        };
        // Small maps are hard to see one pixel per cell.
        let factor = (256 / shape.height.max(shape.width)).clamp(1, 8);
        Image::from_field(map, shape.height, shape.width)
            .upscale(factor)
            .write_png(&out.path(&file))
            .with_context(|| format!("writing {file}"))?;
    }
    let dir = out.commit()?;
    eprintln!(
        "wrote reward.npy, cost.npy and {} picture(s) to {}",
        shape.batch,
        dir.display()
    );
    Ok(())
}
