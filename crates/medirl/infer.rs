//! `medirl infer`: run trained weights on feature maps and write the reward and cost maps
//! (`.npy`) and a colour picture of each cost map; or, with `--log`, along a recording
//! (`infer_log`).

use crate::data_args::user_error;
use crate::infer_log::{infer_log, LogInferArgs, LogInferPaths};
use crate::input_error::input;
use crate::npy::read_float_array;
use crate::output::StagedDir;
use crate::select::NetworkBackendArgs;
use crate::{input_bail, with_backend};
use anyhow::Result;
use clap::Args;
use medirl_core::figure::{cost_figure, ColourScale, MapFigure};
use medirl_core::nn::model::{min_map_size, trained_planes, unfamiliar_channels, Model};
use medirl_core::nn::weights::Standardisation;
use medirl_core::nn::{LayerBackend, Shape4};
use medirl_core::Backend;
use std::path::{Path, PathBuf};

#[derive(Args, Debug)]
// One input of the three, and a missing one names all three.
#[group(id = "input", required = true, multiple = false, args = ["features", "shard", "log"])]
pub struct InferArgs {
    /// Trained weights (safetensors with the architecture in its metadata).
    #[arg(long, value_name = "W.safetensors")]
    weights: PathBuf,
    /// Features: float32/float64 .npy of shape [C][H][W] or [N][C][H][W], or a `medirl
    /// map` output folder. The weights' channels are read by name: from the folder's (or
    /// the .npy's sibling) map.json, or from --channels.
    #[arg(long, value_name = "F.npy|MAP")]
    features: Option<PathBuf>,
    /// The names of the --features planes, in order (e.g.
    /// mean_height,height_variance,visibility,point_count), when no map.json names them.
    #[arg(
        long,
        value_name = "NAMES",
        value_delimiter = ',',
        requires = "features"
    )]
    channels: Vec<String>,
    /// Or every sample of a dataset shard (`medirl dataset build`), e.g. DIR/test.shard.
    #[arg(long, value_name = "S.shard")]
    shard: Option<PathBuf>,
    /// Or a recording (.mcap, rosbag2 directory or .db3): cost maps along it, each from the
    /// scans before its time, written to --out as one MCAP file.
    #[arg(long, value_name = "REC.mcap")]
    log: Option<PathBuf>,
    /// Output directory (with --log: the MCAP file, COSTS.mcap).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    #[command(flatten)]
    backend: NetworkBackendArgs,
    /// Replace a non-empty output directory (or an existing file, with --log).
    #[arg(long)]
    force: bool,
    #[command(flatten)]
    along_log: LogInferArgs,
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

/// Features read for `infer --features`, the weights' channels picked by name when the
/// planes are named.
struct NamedFeatures {
    path: PathBuf,
    shape: Shape4,
    data: Vec<f32>,
    batched: bool,
    /// The pictures' metre scale, when map.json gives it.
    cell_m: Option<f64>,
}

/// `--features F.npy` or a `medirl map` folder: the planes' names from `--channels`, else
/// from the folder's (or the .npy's sibling) `map.json`; with names and weights that name
/// their channels, those channels in the weights' order.
fn read_named_features(
    given: &Path,
    channels: &[String],
    standardisation: Option<&Standardisation>,
) -> Result<NamedFeatures> {
    let (path, summary) = if given.is_dir() {
        let summary = given.join("map.json");
        if !summary.is_file() {
            input_bail!(
                "{}: a folder without map.json (a `medirl map` output folder holds \
                 features.npy and map.json)",
                given.display()
            );
        }
        (given.join("features.npy"), Some(summary))
    } else {
        let sibling = given.with_file_name("map.json");
        (given.to_path_buf(), sibling.is_file().then_some(sibling))
    };
    let (mut shape, mut data, batched) = read_features(&path)?;
    let mut cell_m = None;
    let mut names: Vec<String> = channels.to_vec();
    if let Some(summary) = &summary {
        let text = std::fs::read_to_string(summary)
            .map_err(input(format!("{}: cannot read", summary.display())))?;
        let value: serde_json::Value = serde_json::from_str(&text)
            .map_err(input(format!("{}: not JSON", summary.display())))?;
        cell_m = value["cell_size_m"].as_f64();
        if names.is_empty() {
            if let Some(list) = value["channels"].as_array() {
                names = list
                    .iter()
                    .map(|v| v.as_str().map(str::to_string))
                    .collect::<Option<_>>()
                    .ok_or_else(|| {
                        crate::input_error::InputError(format!(
                            "{}: field channels: not a list of names",
                            summary.display()
                        ))
                    })?;
            }
        }
    }
    if !names.is_empty() {
        if names.len() != shape.channels {
            input_bail!(
                "{}: {} planes, but {} channel names {names:?}",
                path.display(),
                shape.channels,
                names.len()
            );
        }
        let planes = trained_planes(&path, &names, standardisation).map_err(user_error)?;
        if planes.len() != shape.channels || planes.iter().enumerate().any(|(i, &p)| i != p) {
            data = medirl_core::train::dataset::select_planes(
                &data,
                shape.channels,
                shape.plane(),
                &planes,
            );
            shape = Shape4::new(shape.batch, planes.len(), shape.height, shape.width);
        }
    }
    Ok(NamedFeatures {
        path,
        shape,
        data,
        batched,
        cell_m,
    })
}

/// Cells of a demonstration, to draw.
type Drawn = Vec<(usize, usize)>;

/// Features of every sample of a shard, `[N][C][H][W]`, checked against the channel names
/// the network was trained on when the weights record them, and the demonstrations.
fn read_shard_features(
    path: &Path,
    standardisation: Option<&Standardisation>,
) -> Result<(Shape4, Vec<f32>, Vec<Drawn>, f64)> {
    // The shard's errors name the file and sample already.
    let mut set = medirl_data::dataset::training::read_training_set(path).map_err(user_error)?;
    if let Some(notice) = medirl_data::dataset::shard::unchecked_notice(path, set.format_version) {
        eprintln!("{notice}");
    }
    let planes = trained_planes(path, &set.channel_names, standardisation).map_err(user_error)?;
    set.dataset.select_channels(&planes);
    let d = &set.dataset;
    if d.maps.is_empty() {
        input_bail!("{}: the shard holds no samples", path.display());
    }
    let shape = Shape4::new(d.maps.len(), d.channels, d.shape.height, d.shape.width);
    let demos = d
        .samples
        .iter()
        .map(|s| {
            s.demonstration
                .cells()
                .iter()
                .map(|c| (c.row, c.col))
                .collect()
        })
        .collect();
    Ok((shape, d.maps.concat(), demos, f64::from(set.cell_size_m)))
}

pub fn run(args: InferArgs) -> Result<()> {
    let backend = args.backend.open()?;
    with_backend!(&backend, |b| infer_on(b, &args))
}

fn infer_on<B: LayerBackend<Scalar = f32> + Backend>(backend: &B, args: &InferArgs) -> Result<()> {
    let Model {
        mut network,
        standardisation,
    } = Model::load(backend, &args.weights).map_err(user_error)?;
    if let Some(log) = &args.log {
        let paths = LogInferPaths {
            log,
            weights: &args.weights,
            out: &args.out,
            force: args.force,
        };
        return infer_log(
            backend,
            &mut network,
            standardisation.as_ref(),
            &paths,
            &args.along_log,
        );
    }
    let (source, (shape, mut features, batched), demos, cell_m) =
        match (&args.features, &args.shard) {
            (Some(f), _) => {
                let named = read_named_features(f, &args.channels, standardisation.as_ref())?;
                // Without map.json the pictures' metre scale takes --cell-size.
                let cell_m = match named.cell_m {
                    Some(m) => m,
                    None => args.along_log.grid().cell_size_m()?,
                };
                let input = (named.shape, named.data, named.batched);
                (named.path, input, Vec::new(), cell_m)
            }
            (None, Some(shard)) => {
                let (shape, features, demos, cell_m) =
                    read_shard_features(shard, standardisation.as_ref())?;
                (shard.clone(), (shape, features, true), demos, cell_m)
            }
            (None, None) => input_bail!("give --features F.npy, --shard S.shard or --log REC.mcap"),
        };
    let expected = network.architecture().input_channels;
    if shape.channels != expected {
        let trained = standardisation
            .as_ref()
            .filter(|s| !s.channels.is_empty())
            .map_or(String::new(), |s| {
                format!(
                    " (trained on {:?}; name the features' planes with --channels, or give \
                     the map folder)",
                    s.channels
                )
            });
        input_bail!(
            "{}: features have {} channels, but {} (architecture {:?}) expects {expected}{trained}",
            source.display(),
            shape.channels,
            args.weights.display(),
            network.architecture().name
        );
    }
    let min = min_map_size(network.graph());
    if shape.height < min || shape.width < min {
        input_bail!(
            "{}: maps of {} × {} cells; {} (architecture {:?}) needs at least {min} × {min}",
            source.display(),
            shape.height,
            shape.width,
            args.weights.display(),
            network.architecture().name
        );
    }
    // Raw features, as `dataset export` and the shards hold them: standardised as in
    // training.
    if let Some(s) = &standardisation {
        for line in unfamiliar_channels(&features, shape, s) {
            eprintln!("warning: {line}");
        }
        s.apply(&mut features, shape.plane());
    }
    let out = StagedDir::new(&args.out, args.force)?;
    // Eight maps at a time, so memory does not grow with the number of maps.
    let per_map = shape.channels * shape.plane();
    let mut cost = Vec::with_capacity(shape.batch * shape.plane());
    for chunk in features.chunks(8 * per_map) {
        let n = chunk.len() / per_map;
        let input = backend.tensor(
            Shape4::new(n, shape.channels, shape.height, shape.width),
            chunk,
        )?;
        cost.extend(backend.to_host(&network.cost(backend, input)?)?);
    }
    let reward: Vec<f32> = cost.iter().map(|c| -c).collect();
    let dims: Vec<usize> = if batched {
        vec![shape.batch, shape.height, shape.width]
    } else {
        vec![shape.height, shape.width]
    };
    out.write_npy("reward.npy", &dims, &reward)?;
    out.write_npy("cost.npy", &dims, &cost)?;
    // One colour scale for every map of the call, so that they compare colour for colour.
    let scale = ColourScale::spanning([&cost[..]]);
    let arch = network.architecture().name.clone();
    for (i, map) in cost.chunks(shape.plane()).enumerate() {
        let (file, title) = if batched {
            (
                format!("cost_{i:03}.png"),
                format!("sample {i}: {arch} cost"),
            )
        } else {
            ("cost.png".to_string(), format!("{arch} cost"))
        };
        let figure = MapFigure {
            demonstration: demos.get(i).map(Vec::as_slice),
            ..cost_figure(title, map, (shape.height, shape.width), cell_m, scale)
        };
        out.write_figure(&file, &figure)?;
    }
    let dir = out.commit()?;
    let info = backend.info();
    eprintln!(
        "wrote reward.npy, cost.npy and {} picture(s) to {} (network on {}: {})",
        shape.batch,
        dir.display(),
        info.backend,
        info.adapter
    );
    Ok(())
}
