//! Choosing a backend from `--backend cpu|gpu|auto` and `--adapter`.

use anyhow::Result;
use clap::ValueEnum;
use medirl_core::CpuBackend;
use medirl_gpu::{AdapterChoice, GpuBackend};

/// The backend named on the command line.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum BackendKind {
    /// The CPU reference.
    Cpu,
    /// A GPU adapter (--adapter or MEDIRL_ADAPTER picks one); an error when none opens.
    Gpu,
    /// Picked at run time. `solve` and `bench`: a GPU adapter when one opens (hardware
    /// first, else a software one such as lavapipe), else the CPU reference. `train`,
    /// `infer` and `evaluate`: a hardware GPU, else the CPU reference (docs/benchmarks.md).
    Auto,
}

/// A backend picked at run time; [`with_backend!`] runs generic code on whichever it is.
pub enum AnyBackend {
    Cpu(CpuBackend),
    Gpu(Box<GpuBackend>),
}

/// Runs `$body` with `$b` bound to the concrete backend inside an [`AnyBackend`].
#[macro_export]
macro_rules! with_backend {
    ($any:expr, |$b:ident| $body:expr) => {
        match $any {
            $crate::select::AnyBackend::Cpu($b) => $body,
            $crate::select::AnyBackend::Gpu($b) => {
                let $b = &**$b;
                $body
            }
        }
    };
}

/// Opens the requested backend. `auto` takes a GPU adapter when one opens — a hardware GPU
/// first, else a software one such as lavapipe — and the CPU reference only when no
/// adapter opens at all. On this project's 2-core machine lavapipe runs the MDP benchmark
/// (8 maps of 100×100, K = 150) in 230–330 ms against the CPU reference's 320 ms
/// (docs/benchmarks.md), so it is the faster path there too.
pub fn open(kind: BackendKind, adapter: Option<&str>) -> Result<AnyBackend> {
    if let (BackendKind::Cpu, Some(name)) = (kind, adapter) {
        crate::input_bail!(
            "--adapter {name}: --backend cpu runs the CPU reference and opens no adapter \
             (use --backend gpu or auto with --adapter)"
        );
    }
    let choice = AdapterChoice::from_flag_or_env(adapter);
    match kind {
        BackendKind::Cpu => Ok(AnyBackend::Cpu(CpuBackend::new())),
        BackendKind::Gpu => Ok(AnyBackend::Gpu(Box::new(GpuBackend::new(&choice)?))),
        BackendKind::Auto => match GpuBackend::new(&choice) {
            Ok(gpu) => Ok(AnyBackend::Gpu(Box::new(gpu))),
            Err(e) => {
                eprintln!("note: no GPU adapter opened ({e}); using the CPU reference");
                Ok(AnyBackend::Cpu(CpuBackend::new()))
            }
        },
    }
}

/// Opens a backend for work dominated by the network's layers (`train`, `infer`). As
/// [`open`], except that `auto` passes over a software adapter for the CPU reference: on
/// this project's 2-core machine lavapipe runs a whole training step 3.4–4.5× slower than
/// the CPU reference (`medirl bench train-step`, docs/benchmarks.md), while the MDP alone
/// is about even.
pub fn open_for_network(kind: BackendKind, adapter: Option<&str>) -> Result<AnyBackend> {
    let backend = open(kind, adapter)?;
    if kind == BackendKind::Auto {
        if let AnyBackend::Gpu(gpu) = &backend {
            if gpu.is_software() && !AdapterChoice::from_flag_or_env(adapter).is_explicit() {
                eprintln!(
                    "note: {} is a software adapter, slower than the CPU reference for the \
                     network; using the CPU reference (--backend gpu to insist)",
                    gpu.context().adapter_description()
                );
                return Ok(AnyBackend::Cpu(CpuBackend::new()));
            }
        }
    }
    Ok(backend)
}

/// `--backend` and `--adapter` of the commands whose work is mostly the network (`train`,
/// `infer`, `evaluate`).
#[derive(clap::Args, Debug)]
pub struct NetworkBackendArgs {
    /// Where the network and the MDP run; auto takes a hardware GPU, else the CPU
    /// reference, passing over a software adapter (it runs the network slower) unless
    /// --adapter names it.
    #[arg(long, value_enum, default_value_t = BackendKind::Auto)]
    pub backend: BackendKind,
    /// Adapter name substring (also MEDIRL_ADAPTER) for --backend gpu/auto.
    #[arg(long)]
    pub adapter: Option<String>,
}

impl NetworkBackendArgs {
    pub fn open(&self) -> Result<AnyBackend> {
        open_for_network(self.backend, self.adapter.as_deref())
    }
}
