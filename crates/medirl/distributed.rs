//! `--distributed mpi` and `--adapter-per-rank`: the ranks of an `mpirun` job training one
//! network (the loop itself is the library's, `Trainer::advance_among`). A build without
//! the `mpi` feature keeps the flags and refuses them, so it needs no MPI installed.

use crate::input_bail;
use anyhow::Result;
use medirl_core::collective::{Collective, Single};

/// How the ranks of a distributed run talk.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Distributed {
    /// MPI (`mpirun -np R medirl ...`); needs a build with `--features mpi`.
    Mpi,
}

/// The flags of the commands that train across ranks.
#[derive(clap::Args, Debug, Default)]
pub struct DistributedArgs {
    /// Data-parallel across the ranks of an `mpirun` job: each rank steps on its slice of
    /// every batch, gradients and batch-norm statistics are summed with MPI_Allreduce, and
    /// rank 0 alone writes. The batch size must be a multiple of the ranks.
    #[arg(long, value_enum, value_name = "mpi")]
    pub distributed: Option<Distributed>,
    /// With --distributed: each rank opens GPU adapter number OMPI_COMM_WORLD_LOCAL_RANK
    /// (its rank on its machine; counting the adapters of the best kind, among those
    /// --adapter names), so that the ranks of one machine use one GPU each.
    #[arg(long, requires = "distributed")]
    pub adapter_per_rank: bool,
}

/// The group this process trains in: itself alone without --distributed.
pub fn join(args: &DistributedArgs) -> Result<Box<dyn Collective>> {
    match args.distributed {
        None => Ok(Box::new(Single)),
        Some(Distributed::Mpi) => mpi_group(),
    }
}

#[cfg(feature = "mpi")]
fn mpi_group() -> Result<Box<dyn Collective>> {
    let group = medirl_core::collective::MpiCollective::init()?;
    Ok(Box::new(group))
}

#[cfg(not(feature = "mpi"))]
fn mpi_group() -> Result<Box<dyn Collective>> {
    input_bail!(
        "--distributed mpi: this medirl was built without MPI; build it with `cargo build \
         --release --features mpi` (needs an MPI installation, e.g. libopenmpi-dev)"
    )
}

/// The GPU adapter index of this rank with --adapter-per-rank: its rank on this machine,
/// as the MPI launcher says (Open MPI's OMPI_COMM_WORLD_LOCAL_RANK, else MPICH's
/// MPI_LOCALRANKID).
pub fn adapter_index(args: &DistributedArgs) -> Result<Option<usize>> {
    if !args.adapter_per_rank {
        return Ok(None);
    }
    for key in ["OMPI_COMM_WORLD_LOCAL_RANK", "MPI_LOCALRANKID"] {
        if let Ok(value) = std::env::var(key) {
            match value.trim().parse::<usize>() {
                Ok(rank) => return Ok(Some(rank)),
                Err(_) => input_bail!("--adapter-per-rank: {key} = {value:?} is not a rank"),
            }
        }
    }
    input_bail!(
        "--adapter-per-rank: neither OMPI_COMM_WORLD_LOCAL_RANK nor MPI_LOCALRANKID is set; \
         run under mpirun"
    )
}

/// Runs `work` as a rank of `group`. A rank that fails while the others go on would leave
/// them waiting for it in their next all-reduce, so with more than one rank a failure is
/// printed (as `main` prints it) and ends the whole job with its exit status.
pub fn as_rank<T>(group: &dyn Collective, work: impl FnOnce() -> Result<T>) -> Result<T> {
    let result = work();
    if let Err(e) = &result {
        // Ctrl-C and --stop-after-steps stop every rank after the same step
        // (`train::agreed`): they finish MPI together.
        if group.size() > 1 && !e.is::<crate::interrupt::Interrupted>() {
            let code = crate::report_error(e);
            group.abort(i32::from(code));
        }
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn without_distributed_a_process_trains_alone() {
        let group = join(&DistributedArgs::default()).unwrap();
        assert_eq!((group.rank(), group.size()), (0, 1));
        assert_eq!(adapter_index(&DistributedArgs::default()).unwrap(), None);
    }

    /// A build without the feature keeps the flag and says how to get it, as bad input.
    #[cfg(not(feature = "mpi"))]
    #[test]
    fn a_build_without_mpi_refuses_distributed_mpi_as_bad_input() {
        let args = DistributedArgs {
            distributed: Some(Distributed::Mpi),
            adapter_per_rank: false,
        };
        let e = join(&args).err().expect("refused");
        assert!(crate::input_error::is_input(&e), "{e}");
        assert!(e.to_string().contains("--features mpi"), "{e}");
    }
}
