//! Choosing a backend from `--backend cpu|gpu|auto` and `--adapter`.

use anyhow::Result;
use clap::ValueEnum;
use medirl_core::CpuBackend;
use medirl_gpu::{AdapterChoice, GpuBackend};

/// The backend named on the command line.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum BackendKind {
    Cpu,
    Gpu,
    /// The fastest available here: a hardware GPU, else the CPU reference (see docs/benchmarks.md).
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

/// Opens the requested backend. `auto` takes a hardware GPU when there is one, and the CPU
/// reference otherwise (on this project's 2-core CI machine the CPU reference and lavapipe
/// are measured in docs/benchmarks.md).
pub fn open(kind: BackendKind, adapter: Option<&str>) -> Result<AnyBackend> {
    let choice = AdapterChoice::from_flag_or_env(adapter);
    match kind {
        BackendKind::Cpu => Ok(AnyBackend::Cpu(CpuBackend::new())),
        BackendKind::Gpu => Ok(AnyBackend::Gpu(Box::new(GpuBackend::new(&choice)?))),
        BackendKind::Auto => match GpuBackend::new(&choice) {
            Ok(gpu) if !gpu.is_software() || choice.is_explicit() => {
                Ok(AnyBackend::Gpu(Box::new(gpu)))
            }
            _ => Ok(AnyBackend::Cpu(CpuBackend::new())),
        },
    }
}
