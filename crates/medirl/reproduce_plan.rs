//! `medirl reproduce`'s config (`datasets/reproduce-*.toml`) and the stages it gives: each
//! a `medirl` command (simulate, dataset build, dataset inspect, train, evaluate), the
//! directory it writes, the stages it needs, and the config files it reads, written under
//! `DIR/configs/` from the configs the reproduction names.

use crate::input_bail;
use crate::input_error::{input, InputError};
use crate::train_file::TrainFile;
use anyhow::Result;
use medirl_core::evaluation::reproduction::PaperArchitecture;
use medirl_sim::config::SimConfig;
use serde::Deserialize;
use std::ffi::OsString;
use std::path::{Path, PathBuf};

/// The reproduction file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ReproduceFile {
    simulate: SimulateSection,
    #[serde(default)]
    dataset: DatasetSection,
    train: TrainSection,
    #[serde(default)]
    inspect: InspectSection,
    #[serde(default)]
    evaluate: EvaluateSection,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SimulateSection {
    /// The calibrated world's simulator config, relative to the reproduction file.
    config: PathBuf,
    /// The robustness world: the same config with this `[calibration_fault]` appended.
    miscalibration: Miscalibration,
    /// Keep each world's MCAP logs once its dataset is built (false saves the disk the
    /// logs take: 43 GB a world at paper scale).
    #[serde(default = "keep_logs_default")]
    keep_logs: bool,
}

fn keep_logs_default() -> bool {
    true
}

/// `[calibration_fault]` of the simulator config: one lidar's true pitch off its
/// nominal `/tf_static` mount.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Miscalibration {
    lidar: String,
    pitch_error_deg: f64,
}

/// `medirl dataset build` flags; unset: the command's defaults.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct DatasetSection {
    test_percent: Option<u32>,
    seed: Option<u64>,
    spacing_m: Option<f64>,
    demo_length_m: Option<f64>,
    min_demo_length_m: Option<f64>,
    rows: Option<u32>,
    cols: Option<u32>,
    cell_size_m: Option<f64>,
    min_points: Option<u32>,
    window_before_s: Option<f64>,
    window_after_s: Option<f64>,
}

impl DatasetSection {
    fn flags(&self) -> Vec<String> {
        let mut flags = Vec::new();
        let mut add = |flag: &str, value: Option<String>| {
            if let Some(v) = value {
                flags.extend([flag.to_string(), v]);
            }
        };
        let text = |v: Option<f64>| v.map(|v| v.to_string());
        add("--test-percent", self.test_percent.map(|v| v.to_string()));
        add("--seed", self.seed.map(|v| v.to_string()));
        add("--spacing", text(self.spacing_m));
        add("--demo-length", text(self.demo_length_m));
        add("--min-demo-length", text(self.min_demo_length_m));
        add("--rows", self.rows.map(|v| v.to_string()));
        add("--cols", self.cols.map(|v| v.to_string()));
        add("--cell-size", text(self.cell_size_m));
        add("--min-points", self.min_points.map(|v| v.to_string()));
        add("--window-before", text(self.window_before_s));
        add("--window-after", text(self.window_after_s));
        flags
    }
}

/// The training config every architecture starts from, and per architecture the keys of
/// its `[training]` table to override (`network.preset` is set to the architecture).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct TrainSection {
    config: PathBuf,
    #[serde(default)]
    fcn: toml::Table,
    #[serde(default, rename = "pool-fcn")]
    pool_fcn: toml::Table,
    #[serde(default, rename = "ms-fcn")]
    ms_fcn: toml::Table,
    /// Models beyond the paper's three, trained and evaluated beside them: per name, the
    /// `architecture` (a preset) and keys of `[training]` merged over that
    /// architecture's own.
    #[serde(default)]
    variants: std::collections::BTreeMap<String, toml::Table>,
}

/// A model the reproduction trains: one of the paper's architectures, or a variant of
/// one.
#[derive(Clone, Debug, PartialEq)]
pub struct PlannedModel {
    /// Its directory under `models/` and `eval/<split>/`, and its stages' suffix: the
    /// preset for the paper's architectures.
    pub name: String,
    pub architecture: PaperArchitecture,
    /// A variant's overrides in words (`key = value, …`); empty for the paper's.
    pub overrides: String,
}

impl TrainSection {
    fn overrides(&self, a: PaperArchitecture) -> &toml::Table {
        match a {
            PaperArchitecture::Standard => &self.fcn,
            PaperArchitecture::Pooling => &self.pool_fcn,
            PaperArchitecture::MultiScale => &self.ms_fcn,
        }
    }
}

/// `medirl dataset inspect` flags.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct InspectSection {
    samples: Option<u64>,
    learnability_samples: Option<usize>,
}

/// `medirl evaluate` flags; γ and K are the training config's.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct EvaluateSection {
    samples: Option<usize>,
    seed: Option<u64>,
    pictures: Option<usize>,
    /// The costs every cost picture's colour bar spans (`medirl evaluate --colour-range`),
    /// so that the models' and the handcrafted map's pictures compare colour for colour.
    colour_range: Option<[f32; 2]>,
    /// The handcrafted baseline's settings (`medirl evaluate --baseline`), relative to
    /// the reproduction file.
    baseline: Option<PathBuf>,
}

/// Which of the two worlds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum World {
    Calibrated,
    Miscalibrated,
}

impl World {
    pub const BOTH: [World; 2] = [World::Calibrated, World::Miscalibrated];

    /// The suffix of its directories and stage names.
    fn suffix(self) -> &'static str {
        match self {
            World::Calibrated => "",
            World::Miscalibrated => "-miscalibrated",
        }
    }

    /// Its name in `eval/` and in the report.
    pub fn name(self) -> &'static str {
        match self {
            World::Calibrated => "calibrated",
            World::Miscalibrated => "miscalibrated",
        }
    }

    pub fn logs(self, out: &Path) -> PathBuf {
        out.join(format!("sim{}", self.suffix()))
    }

    pub fn data(self, out: &Path) -> PathBuf {
        out.join(format!("data{}", self.suffix()))
    }
}

/// What a stage makes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StageKind {
    Simulate(World),
    Dataset(World),
    Inspect,
    Train(PaperArchitecture),
    Evaluate(World, PaperArchitecture),
}

/// Names a variant may not take: the keys beside the models' in each split of
/// summary.json.
const RESERVED_NAMES: [&str; 4] = ["handcrafted", "best_constant", "oracle", "oracle_capped"];

/// The version of what train and evaluate write (their summary.json): a finished stage
/// of another version is run again on `--resume`, since this build cannot read it.
const REPORT_FORMAT: &str = "report format 2: the paper's classification reading";

/// One stage: a `medirl` command writing one directory.
#[derive(Clone, Debug)]
pub struct Stage {
    pub name: String,
    pub kind: StageKind,
    /// The directory the command writes (staged by the command, renamed when complete).
    pub output: PathBuf,
    /// The command's arguments after `medirl`, without the backend flags; a dataset
    /// build's logs are listed when it runs.
    args: Vec<OsString>,
    /// `--backend` / `--adapter`, for the commands that take them.
    backend: Vec<OsString>,
    /// Indices of the stages whose output it reads.
    pub needs: Vec<usize>,
    /// A dataset build's simulated logs (`--logs DIR/*.mcap`).
    pub logs_from: Option<PathBuf>,
    /// The text of the config files it reads: with the command, what a finished stage must
    /// match to be kept on `--resume`.
    inputs: String,
}

impl Stage {
    fn new(name: String, kind: StageKind, output: PathBuf, args: Vec<OsString>) -> Self {
        Self {
            name,
            kind,
            output,
            args,
            backend: Vec::new(),
            needs: Vec::new(),
            logs_from: None,
            inputs: String::new(),
        }
    }

    /// The command as the report shows it: the logs of a dataset build as their glob.
    pub fn shown(&self) -> String {
        let mut words = vec!["medirl".to_string()];
        for a in self.args.iter().chain(&self.backend) {
            match (&self.logs_from, a.to_str()) {
                (Some(dir), Some(LOGS_GLOB)) => {
                    words.push(shell_word(&dir.join("*.mcap").to_string_lossy()))
                }
                _ => words.push(shell_word(&a.to_string_lossy())),
            }
        }
        words.join(" ")
    }

    /// What decides whether a finished stage still stands: the command without its
    /// backend (which changes where it runs, not what it computes) and its configs.
    pub fn fingerprint(&self) -> String {
        let mut text = String::new();
        for a in &self.args {
            text.push_str(&a.to_string_lossy());
            text.push('\0');
        }
        text.push_str(&self.inputs);
        if matches!(self.kind, StageKind::Train(_) | StageKind::Evaluate(..)) {
            text.push_str(REPORT_FORMAT);
        }
        format!("{:016x}", fnv1a(text.as_bytes()))
    }

    /// The arguments to run it with, the logs of a dataset build listed from the
    /// simulated directory.
    pub fn argv(&self) -> Result<Vec<OsString>> {
        let mut argv = Vec::new();
        for a in self.args.iter().chain(&self.backend) {
            match (&self.logs_from, a.to_str()) {
                (Some(dir), Some(LOGS_GLOB)) => {
                    let logs = mcap_files(dir)?;
                    if logs.is_empty() {
                        input_bail!("stage {}: no .mcap logs in {}", self.name, dir.display());
                    }
                    argv.extend(logs.into_iter().map(OsString::from));
                }
                _ => argv.push(a.clone()),
            }
        }
        Ok(argv)
    }
}

/// FNV-1a, 64 bits: a fingerprint stable across builds and platforms.
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

/// Where a dataset build's `--logs` go in a stage's arguments (replaced by the files).
const LOGS_GLOB: &str = "\0logs";

/// `word` as a shell would need it: bare when plain, else single-quoted.
fn shell_word(word: &str) -> String {
    let plain = !word.is_empty()
        && word
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./=:,+@%*".contains(c));
    if plain {
        word.to_string()
    } else {
        format!("'{}'", word.replace('\'', r"'\''"))
    }
}

/// The `.mcap` files directly in `dir`, sorted.
pub fn mcap_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(anyhow::Error::new(e).context(format!("reading {}", dir.display()))),
    };
    let mut files = Vec::new();
    for entry in entries {
        let path = entry?.path();
        if path.extension().is_some_and(|x| x == "mcap") {
            files.push(path);
        }
    }
    files.sort();
    Ok(files)
}

/// A config file the stages read, written to `DIR/configs/`.
#[derive(Clone, Debug)]
pub struct ConfigFile {
    pub path: PathBuf,
    pub text: String,
}

/// Everything a reproduction runs.
#[derive(Debug)]
pub struct Plan {
    /// In order: a stage's needs come before it.
    pub stages: Vec<Stage>,
    pub configs: Vec<ConfigFile>,
    pub keep_logs: bool,
    /// The miscalibrated world's difference, in words.
    pub miscalibration: String,
    /// The variants beyond the paper's three architectures, in name order.
    pub variants: Vec<PlannedModel>,
}

/// Reads `TOML` relative to the reproduction file, naming both in errors.
fn read_beside(
    reproduction: &Path,
    name: &str,
    key: &str,
    path: &Path,
) -> Result<(PathBuf, String)> {
    let base = reproduction.parent().unwrap_or(Path::new(""));
    let full = base.join(path);
    let text = std::fs::read_to_string(&full).map_err(input(format!(
        "{name}: {key} = {:?}: cannot read {}",
        path.display().to_string(),
        full.display()
    )))?;
    Ok((full, text))
}

/// Merges `over` into `base`, tables key by key, any other value replaced.
fn merge(base: &mut toml::Table, over: &toml::Table) {
    for (key, value) in over {
        match (base.get_mut(key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            _ => {
                base.insert(key.clone(), value.clone());
            }
        }
    }
}

/// One architecture's training config: `base` with `over` merged into `[training]` and
/// the preset set; checked as `medirl train` would.
fn training_config(
    name: &str,
    base_path: &Path,
    base: &str,
    a: PaperArchitecture,
    overs: &[(&str, &toml::Table)],
) -> Result<(String, TrainFile)> {
    let shown = base_path.display();
    let mut table: toml::Table = toml::from_str(base).map_err(input(format!("{shown}")))?;
    let training = table
        .entry("training")
        .or_insert_with(|| toml::Value::Table(toml::Table::new()));
    let Some(training) = training.as_table_mut() else {
        input_bail!("{shown}: training must be a table");
    };
    for (_, over) in overs {
        merge(training, over);
    }
    let table_names: Vec<&str> = overs.iter().map(|(t, _)| *t).collect();
    let tables = table_names.join("] and [");
    let network = training
        .entry("network")
        .or_insert_with(|| toml::Value::Table(toml::Table::new()));
    let Some(network) = network.as_table_mut() else {
        input_bail!("{name}: [{tables}]: network must be a table");
    };
    if network.contains_key("layers") {
        input_bail!(
            "{name}: [{tables}] on {shown}: network.layers is set; reproduce trains the paper's presets"
        );
    }
    network.insert("preset".into(), toml::Value::String(a.preset().into()));
    let where_ = format!("{name}: [{tables}] on {shown}");
    let file: TrainFile = toml::Value::Table(table.clone())
        .try_into()
        .map_err(|e| InputError(format!("{where_}: {}", e.message().trim())))?;
    if file.synthetic.is_some() || file.held_out_maps.is_some() {
        input_bail!("{shown}: [synthetic] and held_out_maps are for the synthetic world; reproduce trains on its datasets");
    }
    file.training.check().map_err(input(&where_))?;
    let text = format!(
        "# Written by medirl reproduce: {shown} with [{tables}] of {name} merged into [training].\n{}",
        toml::to_string(&table).map_err(|e| anyhow::anyhow!("writing a training config: {e}"))?
    );
    Ok((text, file))
}

/// `--backend` and `--adapter` as flags.
pub fn backend_flags(backend: &crate::select::NetworkBackendArgs) -> Vec<OsString> {
    use clap::ValueEnum;
    let mut flags = Vec::new();
    if let Some(v) = backend.backend.to_possible_value() {
        flags.extend([OsString::from("--backend"), OsString::from(v.get_name())]);
    }
    if let Some(a) = &backend.adapter {
        flags.extend([OsString::from("--adapter"), OsString::from(a)]);
    }
    flags
}

impl Plan {
    /// Reads the reproduction file at `path` and lays out its stages writing under `out`.
    /// Every input error (a missing or bad config, an unknown key, a flag the commands
    /// refuse) is found here, before anything runs.
    pub fn read(path: &Path, out: &Path, backend: Vec<OsString>) -> Result<Plan> {
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(input(format!("{name}: cannot read")))?;
        let file: ReproduceFile = toml::from_str(&text).map_err(|e| {
            InputError(format!(
                "{name}: {}",
                medirl_core::train::config::describe_toml_error(&text, &e)
            ))
        })?;
        let configs_dir = out.join("configs");
        let mut configs = vec![ConfigFile {
            path: configs_dir.join("reproduce.toml"),
            text: text.clone(),
        }];

        // The two worlds.
        let (sim_path, sim_text) =
            read_beside(path, &name, "simulate.config", &file.simulate.config)?;
        let sim = SimConfig::parse(&sim_text, &sim_path.display().to_string())
            .map_err(|e| InputError(e.to_string()))?;
        if sim.calibration_fault.is_some() {
            input_bail!(
                "{name}: simulate.config = {}: has a [calibration_fault]; the calibrated world must have none",
                sim_path.display()
            );
        }
        let fault = &file.simulate.miscalibration;
        let miscalibrated_text = format!(
            "# Written by medirl reproduce: {} with [simulate.miscalibration] of {name} as its calibration fault.\n{sim_text}\n[calibration_fault]\nlidar = {}\npitch_error_deg = {:?}\n",
            sim_path.display(),
            toml::Value::String(fault.lidar.clone()),
            fault.pitch_error_deg
        );
        SimConfig::parse(
            &miscalibrated_text,
            &format!(
                "{name}: [simulate.miscalibration] on {}",
                sim_path.display()
            ),
        )
        .map_err(|e| InputError(e.to_string()))?;
        let sim_configs = [
            configs_dir.join("sim.toml"),
            configs_dir.join("sim-miscalibrated.toml"),
        ];
        configs.push(ConfigFile {
            path: sim_configs[0].clone(),
            text: sim_text,
        });
        configs.push(ConfigFile {
            path: sim_configs[1].clone(),
            text: miscalibrated_text,
        });

        // One training config per architecture, under one MDP.
        let (train_path, train_text) =
            read_beside(path, &name, "train.config", &file.train.config)?;
        let mut mdp = None;
        let mut train_configs = Vec::new();
        let mut models: Vec<PlannedModel> = PaperArchitecture::ALL
            .iter()
            .map(|&a| PlannedModel {
                name: a.preset().to_string(),
                architecture: a,
                overrides: String::new(),
            })
            .collect();
        for (variant, table) in &file.train.variants {
            let plain = variant
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || "-_+".contains(c));
            if variant.is_empty() || !plain || models.iter().any(|m| &m.name == variant) {
                input_bail!(
                    "{name}: [train.variants.{variant}]: a variant needs a name of letters, \
                     digits, '-', '_' or '+' that no other model has"
                );
            }
            // Its stages are train-NAME, evaluate-NAME and evaluate-miscalibrated-NAME, and
            // its figures sit in summary.json beside the references' keys: no name may
            // make either ambiguous.
            if RESERVED_NAMES.contains(&variant.as_str()) || variant.starts_with("miscalibrated") {
                input_bail!(
                    "{name}: [train.variants.{variant}]: {variant:?} is reserved (the names \
                     {} and any name starting \"miscalibrated\" are taken by the report)",
                    RESERVED_NAMES.join(", ")
                );
            }
            let architecture = match table.get("architecture").and_then(|v| v.as_str()) {
                Some(p) => match PaperArchitecture::ALL.iter().find(|a| a.preset() == p) {
                    Some(&a) => a,
                    None => input_bail!(
                        "{name}: [train.variants.{variant}]: architecture = {p:?} is none of \
                         fcn, pool-fcn, ms-fcn"
                    ),
                },
                None => input_bail!(
                    "{name}: [train.variants.{variant}]: architecture (fcn, pool-fcn or ms-fcn) \
                     is missing"
                ),
            };
            models.push(PlannedModel {
                name: variant.clone(),
                architecture,
                overrides: table
                    .iter()
                    .filter(|(k, _)| *k != "architecture")
                    .map(|(k, v)| format!("{k} = {v}"))
                    .collect::<Vec<_>>()
                    .join(", "),
            });
        }
        for m in &models {
            let a = m.architecture;
            let own = format!("train.{}", a.preset());
            let variant_table = format!("train.variants.{}", m.name);
            let variant = file.train.variants.get(&m.name).map(|t| {
                let mut t = t.clone();
                t.remove("architecture");
                t
            });
            let mut overs = vec![(own.as_str(), file.train.overrides(a))];
            if let Some(t) = &variant {
                overs.push((variant_table.as_str(), t));
            }
            let (text, parsed) = training_config(&name, &train_path, &train_text, a, &overs)?;
            let this = (parsed.training.discount, parsed.training.iterations);
            match mdp {
                None => mdp = Some(this),
                Some(first) if first != this => input_bail!(
                    "{name}: [{}]: discount {} and iterations {} differ from fcn's {} and {}: \
                     the tables compare NLLs under one MDP",
                    if variant.is_some() {
                        &variant_table
                    } else {
                        &own
                    },
                    this.0,
                    this.1,
                    first.0,
                    first.1
                ),
                Some(_) => {}
            }
            let p = configs_dir.join(format!("train-{}.toml", m.name));
            train_configs.push(p.clone());
            configs.push(ConfigFile { path: p, text });
        }
        let (discount, iterations) = mdp.expect("three architectures");
        let baseline = match &file.evaluate.baseline {
            Some(b) => {
                let (_, text) = read_beside(path, &name, "evaluate.baseline", b)?;
                let p = configs_dir.join("baseline.toml");
                configs.push(ConfigFile {
                    path: p.clone(),
                    text,
                });
                Some(p)
            }
            None => None,
        };
        let text_of = |p: &Path| {
            configs
                .iter()
                .find(|c| c.path == p)
                .map(|c| c.text.clone())
                .unwrap_or_default()
        };

        let os = |s: &str| OsString::from(s);
        let mut stages: Vec<Stage> = Vec::new();
        let mut push = |stage: Stage| {
            stages.push(stage);
            stages.len() - 1
        };
        let mut simulated = Vec::new();
        for (world, config) in World::BOTH.iter().zip(&sim_configs) {
            let output = world.logs(out);
            let args = vec![
                os("simulate"),
                os("--config"),
                config.into(),
                os("--out"),
                output.clone().into(),
            ];
            simulated.push(push(Stage {
                inputs: text_of(config),
                ..Stage::new(
                    format!("simulate{}", world.suffix()),
                    StageKind::Simulate(*world),
                    output,
                    args,
                )
            }));
        }
        let mut built = Vec::new();
        for (world, &sim_stage) in World::BOTH.iter().zip(&simulated) {
            let output = world.data(out);
            let mut args = vec![os("dataset"), os("build"), os("--logs"), os(LOGS_GLOB)];
            args.extend([os("--out"), output.clone().into()]);
            args.extend(file.dataset.flags().into_iter().map(OsString::from));
            built.push(push(Stage {
                needs: vec![sim_stage],
                logs_from: Some(world.logs(out)),
                ..Stage::new(
                    format!("dataset{}", world.suffix()),
                    StageKind::Dataset(*world),
                    output,
                    args,
                )
            }));
        }
        let inspect_out = out.join("inspect");
        let mut args = vec![
            os("dataset"),
            os("inspect"),
            World::Calibrated.data(out).into(),
            os("--out"),
            inspect_out.clone().into(),
            os("--discount"),
            os(&discount.to_string()),
            os("--iterations"),
            os(&iterations.to_string()),
        ];
        if let Some(n) = file.inspect.samples {
            args.extend([os("--samples"), os(&n.to_string())]);
        }
        if let Some(n) = file.inspect.learnability_samples {
            args.extend([os("--learnability-samples"), os(&n.to_string())]);
        }
        push(Stage {
            needs: vec![built[0]],
            ..Stage::new("inspect".into(), StageKind::Inspect, inspect_out, args)
        });
        let weights = |m: &PlannedModel| out.join("models").join(&m.name);
        let mut trained = Vec::new();
        // The references (best constant, handcrafted costs, oracle fit) depend on the split,
        // not the network: the first network's run or evaluation of a split fits them and
        // the others reuse them (`--references`), which saves most of their scoring time.
        let first_run = weights(&models[0]).join("summary.json");
        for (m, config) in models.iter().zip(&train_configs) {
            let mut args = vec![
                os("train"),
                os("--config"),
                config.into(),
                os("--dataset"),
                World::Calibrated.data(out).into(),
                os("--out"),
                weights(m).into(),
            ];
            let mut needs = vec![built[0]];
            if let Some(&fitted) = trained.first() {
                args.extend([os("--references"), first_run.clone().into()]);
                needs.push(fitted);
            }
            trained.push(push(Stage {
                needs,
                backend: backend.clone(),
                inputs: text_of(config),
                ..Stage::new(
                    format!("train-{}", m.name),
                    StageKind::Train(m.architecture),
                    weights(m),
                    args,
                )
            }));
        }
        for (world, &data_stage) in World::BOTH.iter().zip(&built) {
            let mut first_evaluation = None;
            for (m, &train_stage) in models.iter().zip(&trained) {
                let output = out.join("eval").join(world.name()).join(&m.name);
                let mut args = vec![
                    os("evaluate"),
                    os("--weights"),
                    weights(m).join("weights.safetensors").into(),
                    os("--shard"),
                    world.data(out).join("test.shard").into(),
                    os("--out"),
                    output.clone().into(),
                    os("--discount"),
                    os(&discount.to_string()),
                    os("--iterations"),
                    os(&iterations.to_string()),
                ];
                let e = &file.evaluate;
                for (flag, v) in [
                    ("--samples", e.samples.map(|v| v.to_string())),
                    ("--seed", e.seed.map(|v| v.to_string())),
                    ("--pictures", e.pictures.map(|v| v.to_string())),
                    (
                        "--colour-range",
                        e.colour_range.map(|[lo, hi]| format!("{lo},{hi}")),
                    ),
                ] {
                    if let Some(v) = v {
                        args.extend([os(flag), os(&v)]);
                    }
                }
                let mut inputs = String::new();
                if let Some(b) = &baseline {
                    args.extend([os("--baseline"), b.into()]);
                    inputs = text_of(b);
                }
                let mut needs = vec![data_stage, train_stage];
                match first_evaluation {
                    Some((stage, ref summary)) => {
                        args.extend([os("--references"), OsString::from(summary)]);
                        needs.push(stage);
                    }
                    // The first network's run scored the calibrated split with the default
                    // rule; with another rule its evaluation fits its own.
                    None if *world == World::Calibrated && baseline.is_none() => {
                        args.extend([os("--references"), first_run.clone().into()]);
                        needs.push(trained[0]);
                    }
                    None => {}
                }
                let summary = output.join("summary.json");
                let index = push(Stage {
                    needs,
                    backend: backend.clone(),
                    inputs,
                    ..Stage::new(
                        format!("evaluate{}-{}", world.suffix(), m.name),
                        StageKind::Evaluate(*world, m.architecture),
                        output,
                        args,
                    )
                });
                if first_evaluation.is_none() {
                    first_evaluation = Some((index, summary));
                }
            }
        }
        // Every command must parse as the command line would (a bad flag value in the
        // reproduction file fails here, not after hours of earlier stages).
        for stage in &stages {
            let mut argv: Vec<OsString> = stage
                .args
                .iter()
                .map(|a| {
                    if a == LOGS_GLOB {
                        os("x.mcap")
                    } else {
                        a.clone()
                    }
                })
                .collect();
            argv.extend(stage.backend.iter().cloned());
            crate::parse_args(&argv).map_err(|e| {
                InputError(format!(
                    "{name}: stage {}: {}",
                    stage.name,
                    crate::one_line(&e)
                ))
            })?;
        }
        Ok(Plan {
            stages,
            configs,
            keep_logs: file.simulate.keep_logs,
            miscalibration: format!(
                "the {} lidar's true pitch {}° off its mount while /tf_static says nominal",
                fault.lidar, fault.pitch_error_deg
            ),
            variants: models.split_off(PaperArchitecture::ALL.len()),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn datasets() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("datasets")
    }

    #[test]
    fn the_small_reproduction_lays_out_seventeen_stages_in_order() {
        let plan = Plan::read(
            &datasets().join("reproduce-small.toml"),
            Path::new("out"),
            vec!["--backend".into(), "cpu".into()],
        )
        .unwrap();
        let names: Vec<&str> = plan.stages.iter().map(|s| s.name.as_str()).collect();
        assert_eq!(names.len(), 17);
        assert_eq!(
            &names[..5],
            [
                "simulate",
                "simulate-miscalibrated",
                "dataset",
                "dataset-miscalibrated",
                "inspect"
            ]
        );
        // The paper's three architectures, then the variant beyond the paper.
        assert_eq!(
            &names[5..9],
            [
                "train-fcn",
                "train-pool-fcn",
                "train-ms-fcn",
                "train-ms-fcn-negatives"
            ]
        );
        for (i, s) in plan.stages.iter().enumerate() {
            assert!(s.needs.iter().all(|&d| d < i), "{}", s.name);
        }
        assert_eq!(
            plan.stages[2].shown(),
            "medirl dataset build --logs out/sim/*.mcap --out out/data --test-percent 20 --seed 0 \
             --window-before 3 --window-after 3"
        );
        assert!(plan.stages[15]
            .shown()
            .starts_with("medirl evaluate --weights out/models/ms-fcn/weights.safetensors --shard out/data-miscalibrated/test.shard --out out/eval/miscalibrated/ms-fcn"));
        assert!(plan.stages[16].shown().ends_with("--backend cpu"));
        // The first network's run fits the references of the calibrated split and its
        // evaluation of the miscalibrated one; the others reuse them.
        let references = |i: usize| {
            let shown = plan.stages[i].shown();
            shown
                .split_once("--references ")
                .map(|(_, rest)| rest.split(' ').next().unwrap().to_string())
        };
        assert_eq!(references(5), None);
        for i in [6, 7, 8, 9] {
            assert_eq!(
                references(i).as_deref(),
                Some("out/models/fcn/summary.json")
            );
            assert!(plan.stages[i].needs.contains(&5), "{}", plan.stages[i].name);
        }
        for i in [10, 11, 12] {
            assert_eq!(
                references(i).as_deref(),
                Some("out/eval/calibrated/fcn/summary.json")
            );
            assert!(plan.stages[i].needs.contains(&9));
        }
        assert_eq!(references(13), None);
        for i in [14, 15, 16] {
            assert_eq!(
                references(i).as_deref(),
                Some("out/eval/miscalibrated/fcn/summary.json")
            );
            assert!(plan.stages[i].needs.contains(&13));
        }
    }

    /// `datasets/reproduce-small.toml` with its configs named by absolute path and `extra`
    /// appended, written to `dir`.
    fn small_with(dir: &Path, extra: &str) -> PathBuf {
        let text = std::fs::read_to_string(datasets().join("reproduce-small.toml")).unwrap();
        let absolute = |name: &str| datasets().join(name).display().to_string();
        let text = text
            .replace(
                "config = \"sim-blockages-dense.toml\"",
                &format!("config = {:?}", absolute("sim-blockages-dense.toml")),
            )
            .replace(
                "config = \"train-sim-blockages.toml\"",
                &format!("config = {:?}", absolute("train-sim-blockages.toml")),
            );
        let path = dir.join("reproduce.toml");
        std::fs::write(&path, format!("{text}\n{extra}")).unwrap();
        path
    }

    #[test]
    fn a_variant_is_trained_and_evaluated_beside_the_papers_architectures() {
        let dir = tempfile::tempdir().unwrap();
        let base = Plan::read(&small_with(dir.path(), ""), Path::new("out"), Vec::new()).unwrap();
        let path = small_with(
            dir.path(),
            "[train.variants.fcn-ranked]\narchitecture = \"fcn\"\n\
             negatives = \"lidar\"\nnegative_weight = 50.0\n",
        );
        let plan = Plan::read(&path, Path::new("out"), Vec::new()).unwrap();
        assert_eq!(plan.stages.len(), base.stages.len() + 3);
        assert_eq!(
            plan.variants.iter().find(|v| v.name == "fcn-ranked"),
            Some(&PlannedModel {
                name: "fcn-ranked".into(),
                architecture: PaperArchitecture::Standard,
                overrides: "negative_weight = 50.0, negatives = \"lidar\"".into(),
            })
        );
        let stage = |name: &str| plan.stages.iter().find(|s| s.name == name).unwrap();
        let train = stage("train-fcn-ranked");
        assert!(train
            .shown()
            .contains("--out out/models/fcn-ranked --references out/models/fcn/summary.json"));
        for name in ["evaluate-fcn-ranked", "evaluate-miscalibrated-fcn-ranked"] {
            assert!(
                stage(name)
                    .shown()
                    .contains("fcn-ranked/weights.safetensors"),
                "{name}"
            );
        }
        // Its config is fcn's with the variant's keys; fcn's own is unchanged.
        let config = |name: &str| {
            let text = &plan
                .configs
                .iter()
                .find(|c| c.path.ends_with(name))
                .unwrap()
                .text;
            toml::from_str::<TrainFile>(text).unwrap()
        };
        let variant = config("train-fcn-ranked.toml");
        assert_eq!(variant.training.ranking(), Some((50.0, 1.0)));
        assert_eq!(variant.training.network.preset, "fcn");
        assert_eq!(config("train-fcn.toml").training.ranking(), None);
        // The paper's models keep their stages and fingerprints.
        for s in &base.stages {
            assert_eq!(stage(&s.name).fingerprint(), s.fingerprint(), "{}", s.name);
        }
        for (extra, says) in [
            (
                "[train.variants.fcn]\narchitecture = \"fcn\"\n",
                "that no other model has",
            ),
            (
                "[train.variants.x]\nnegatives = \"lidar\"\n",
                "architecture",
            ),
            (
                "[train.variants.oracle]\narchitecture = \"fcn\"\n",
                "\"oracle\" is reserved",
            ),
            (
                "[train.variants.miscalibrated-fcn]\narchitecture = \"fcn\"\n",
                "is reserved",
            ),
            (
                "[train.variants.x]\narchitecture = \"unet\"\n",
                "\"unet\" is none of",
            ),
            (
                "[train.variants.x]\narchitecture = \"fcn\"\nnegative_weight = 5.0\n",
                "negative_weight = 5: needs negatives",
            ),
        ] {
            let path = small_with(dir.path(), extra);
            let e = Plan::read(&path, Path::new("out"), Vec::new())
                .unwrap_err()
                .to_string();
            assert!(e.contains(says), "{extra}: {e}");
        }
    }

    /// The miscalibrated world is the calibrated one with the reproduction's calibration
    /// fault and nothing else changed.
    #[test]
    fn the_miscalibrated_world_is_the_world_with_one_lidar_off() {
        let plan = Plan::read(
            &datasets().join("reproduce-small.toml"),
            Path::new("out"),
            Vec::new(),
        )
        .unwrap();
        let generated = &plan
            .configs
            .iter()
            .find(|c| c.path.ends_with("sim-miscalibrated.toml"))
            .unwrap()
            .text;
        let ours = SimConfig::parse(generated, "generated").unwrap();
        let fault = ours.calibration_fault.clone().unwrap();
        assert_eq!((fault.lidar.as_str(), fault.pitch_error_deg), ("left", 1.0));
        let mut theirs = SimConfig::load(&datasets().join("sim-blockages-dense.toml")).unwrap();
        assert!(theirs.calibration_fault.is_none());
        theirs.calibration_fault = Some(fault);
        assert_eq!(format!("{ours:?}"), format!("{theirs:?}"));
    }

    #[test]
    fn the_paper_reproduction_reads() {
        let plan = Plan::read(
            &datasets().join("reproduce-paper.toml"),
            Path::new("out"),
            Vec::new(),
        )
        .unwrap();
        assert!(!plan.keep_logs);
    }

    #[test]
    fn a_fingerprint_ignores_the_backend_but_not_the_configs() {
        let read = |backend: &str| {
            Plan::read(
                &datasets().join("reproduce-small.toml"),
                Path::new("out"),
                vec!["--backend".into(), backend.into()],
            )
            .unwrap()
        };
        let (cpu, gpu) = (read("cpu"), read("gpu"));
        assert_eq!(cpu.stages[5].fingerprint(), gpu.stages[5].fingerprint());
        let mut changed = cpu.stages[5].clone();
        changed.inputs.push_str("\nepochs = 5\n");
        assert_ne!(changed.fingerprint(), cpu.stages[5].fingerprint());
    }

    /// A train or evaluate stage finished by a build that wrote another report format is
    /// run again on `--resume`; the stages before them are kept.
    #[test]
    fn the_report_format_is_part_of_the_fingerprints_of_train_and_evaluate() {
        let plan = Plan::read(
            &datasets().join("reproduce-small.toml"),
            Path::new("out"),
            Vec::new(),
        )
        .unwrap();
        for stage in &plan.stages {
            let mut text = String::new();
            for a in &stage.args {
                text.push_str(&a.to_string_lossy());
                text.push('\0');
            }
            text.push_str(&stage.inputs);
            let without = format!("{:016x}", fnv1a(text.as_bytes()));
            let reports = matches!(stage.kind, StageKind::Train(_) | StageKind::Evaluate(..));
            assert_eq!(stage.fingerprint() != without, reports, "{}", stage.name);
        }
    }

    #[test]
    fn words_are_quoted_only_when_a_shell_needs_it() {
        assert_eq!(shell_word("out/data"), "out/data");
        assert_eq!(shell_word("my out"), "'my out'");
        assert_eq!(shell_word("it's"), r"'it'\''s'");
    }
}
