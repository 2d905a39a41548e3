//! Choosing a backend from `--backend cpu|gpu|auto` and `--adapter`.

use crate::input_error::InputError;
use anyhow::Result;
use clap::ValueEnum;
use medirl_core::simd::CpuPath;
use medirl_core::{CpuBackend, FastCpuBackend};
use medirl_gpu::{AdapterChoice, GpuBackend};

/// The backend named on the command line.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum BackendKind {
    /// The fast CPU path: vectorised MDP and GEMM convolutions, with the widest vector
    /// instructions this processor has (AVX-512, AVX2, else portable code).
    Cpu,
    /// The plain CPU reference every other path is tested against.
    CpuReference,
    Gpu,
    /// The fastest path here: a hardware GPU, else the fast CPU path (see
    /// docs/benchmarks.md).
    Auto,
}

/// A backend picked at run time; [`with_backend!`] runs generic code on whichever it is.
pub enum AnyBackend {
    Cpu(FastCpuBackend),
    CpuReference(CpuBackend),
    Gpu(Box<GpuBackend>),
}

impl AnyBackend {
    /// The vector path of the fast CPU backend; `None` on the others.
    pub fn cpu_path(&self) -> Option<CpuPath> {
        match self {
            AnyBackend::Cpu(cpu) => Some(cpu.path()),
            _ => None,
        }
    }
}

/// Runs `$body` with `$b` bound to the concrete backend inside an [`AnyBackend`].
#[macro_export]
macro_rules! with_backend {
    ($any:expr, |$b:ident| $body:expr) => {
        match $any {
            $crate::select::AnyBackend::Cpu($b) => $body,
            $crate::select::AnyBackend::CpuReference($b) => $body,
            $crate::select::AnyBackend::Gpu($b) => {
                let $b = &**$b;
                $body
            }
        }
    };
}

/// The fast CPU backend, saying on stderr which vector path it took.
fn fast_cpu() -> AnyBackend {
    let cpu = FastCpuBackend::new();
    eprintln!("note: fast CPU path: {}", cpu.path());
    AnyBackend::Cpu(cpu)
}

/// Opens the requested backend. `auto` takes a hardware GPU adapter when one opens (or the
/// adapter named by `--adapter` / MEDIRL_ADAPTER, software or not), else the fast CPU path:
/// on this project's 2-core machine it runs the MDP benchmark (8 maps of 100×100, K = 150)
/// and a training step several times faster than lavapipe, Mesa's software Vulkan
/// (docs/benchmarks.md). It says on stderr what it chose.
pub fn open(kind: BackendKind, adapter: Option<&str>) -> Result<AnyBackend> {
    open_nth(kind, adapter, None)
}

/// [`open`], with `index` (`--adapter-per-rank`: the rank on its machine) picking the
/// index-th GPU adapter; there is then no fallback to the CPU, so a rank without its own
/// GPU says so.
pub fn open_nth(
    kind: BackendKind,
    adapter: Option<&str>,
    index: Option<usize>,
) -> Result<AnyBackend> {
    if let (BackendKind::Cpu | BackendKind::CpuReference, Some(i)) = (kind, index) {
        crate::input_bail!(
            "--adapter-per-rank (adapter {i} on this rank): --backend {} runs on the CPU and \
             opens no adapter (use --backend gpu)",
            if kind == BackendKind::Cpu {
                "cpu"
            } else {
                "cpu-reference"
            }
        );
    }
    if let Some(i) = index {
        let choice = AdapterChoice::from_flag_or_env(adapter).nth(i);
        return match GpuBackend::new(&choice) {
            Ok(gpu) => Ok(AnyBackend::Gpu(Box::new(gpu))),
            Err(e) => Err(anyhow::Error::new(InputError(format!(
                "--adapter-per-rank: this rank (local rank {i}) has no GPU adapter of its own: \
                 {e}; start at most as many ranks per machine as it has GPUs"
            )))),
        };
    }
    if let (BackendKind::Cpu | BackendKind::CpuReference, Some(name)) = (kind, adapter) {
        crate::input_bail!(
            "--adapter {name}: --backend {} runs on the CPU and opens no adapter \
             (use --backend gpu or auto with --adapter)",
            if kind == BackendKind::Cpu {
                "cpu"
            } else {
                "cpu-reference"
            }
        );
    }
    let choice = AdapterChoice::from_flag_or_env(adapter);
    match kind {
        BackendKind::Cpu => Ok(fast_cpu()),
        BackendKind::CpuReference => Ok(AnyBackend::CpuReference(CpuBackend::new())),
        BackendKind::Gpu => match GpuBackend::new(&choice) {
            Ok(gpu) => Ok(AnyBackend::Gpu(Box::new(gpu))),
            Err(e) => Err(anyhow::Error::new(InputError(format!(
                "--backend gpu: no GPU adapter opened ({e}); use --backend cpu"
            )))),
        },
        BackendKind::Auto => match GpuBackend::new(&choice) {
            Ok(gpu) if !gpu.is_software() || choice.is_explicit() => {
                eprintln!(
                    "note: --backend auto chose the GPU adapter {}",
                    gpu.context().adapter_description()
                );
                Ok(AnyBackend::Gpu(Box::new(gpu)))
            }
            Ok(gpu) => {
                eprintln!(
                    "note: --backend auto passed over the software adapter {}, slower here \
                     than the fast CPU path (--backend gpu to insist)",
                    gpu.context().adapter_description()
                );
                Ok(fast_cpu())
            }
            Err(e) => {
                eprintln!("note: --backend auto: no GPU adapter opened ({e})");
                Ok(fast_cpu())
            }
        },
    }
}

/// `--backend` and `--adapter` of the commands whose work is mostly the network (`train`,
/// `infer`, `evaluate`).
#[derive(clap::Args, Debug)]
pub struct NetworkBackendArgs {
    /// Where the network and the MDP run; auto takes a hardware GPU, else the fast CPU
    /// path, passing over a software adapter (it runs both slower) unless --adapter names it.
    #[arg(long, value_enum, default_value_t = BackendKind::Auto)]
    pub backend: BackendKind,
    /// Adapter name substring (also MEDIRL_ADAPTER) for --backend gpu/auto.
    #[arg(long)]
    pub adapter: Option<String>,
}

impl NetworkBackendArgs {
    pub fn open(&self) -> Result<AnyBackend> {
        open(self.backend, self.adapter.as_deref())
    }

    /// [`NetworkBackendArgs::open`] for a rank with its own adapter (`index`).
    pub fn open_nth(&self, index: Option<usize>) -> Result<AnyBackend> {
        open_nth(self.backend, self.adapter.as_deref(), index)
    }
}
