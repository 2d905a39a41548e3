//! The processes that train one network together (data parallelism): each holds the same
//! weights, takes its slice of every mini-batch, and sums what the whole batch needs with
//! an all-reduce, so that every process applies the same update.
//!
//! [`Single`] is the one process of an ordinary run (every sum is the value itself);
//! [`MpiCollective`] (feature `mpi`) the ranks of an `mpirun` job.

use std::time::{Duration, Instant};

/// An all-reduce that failed (the MPI library reports most failures by aborting the job).
#[derive(Debug, thiserror::Error)]
#[error("all-reduce across ranks: {0}")]
pub struct CollectiveError(pub String);

/// The ranks one batch is split across.
pub trait Collective {
    /// This process's rank, `0..size()`.
    fn rank(&self) -> usize;
    /// How many ranks take part.
    fn size(&self) -> usize;
    /// Replaces `values` on every rank by their elementwise sum over the ranks.
    fn all_reduce_sum_f64(&self, values: &mut [f64]) -> Result<(), CollectiveError>;
    /// As [`Collective::all_reduce_sum_f64`] for f32 values (the gradients).
    fn all_reduce_sum_f32(&self, values: &mut [f32]) -> Result<(), CollectiveError>;
    /// Time spent in the all-reduces so far (what a benchmark reports as communication).
    fn reduce_time(&self) -> Duration {
        Duration::ZERO
    }

    /// Ends every rank of the job with exit status `code`, where one rank failed alone: the
    /// others would otherwise wait for it in their next all-reduce (or in MPI's finalise)
    /// for ever. A group of one has nothing to end and returns.
    fn abort(&self, code: i32) {
        let _ = code;
    }

    /// Whether this is rank 0, the one that writes the run's files.
    fn is_root(&self) -> bool {
        self.rank() == 0
    }

    /// Samples `[rank·n/R, (rank+1)·n/R)` of a batch of `n` — this rank's slice. Every
    /// rank gets at least one sample when `n ≥ R`.
    fn slice(&self, n: usize) -> std::ops::Range<usize> {
        let (r, size) = (self.rank(), self.size().max(1));
        r * n / size..(r + 1) * n / size
    }
}

/// One process alone: every all-reduce leaves its values as they are.
#[derive(Clone, Copy, Debug, Default)]
pub struct Single;

impl Collective for Single {
    fn rank(&self) -> usize {
        0
    }

    fn size(&self) -> usize {
        1
    }

    fn all_reduce_sum_f64(&self, _values: &mut [f64]) -> Result<(), CollectiveError> {
        Ok(())
    }

    fn all_reduce_sum_f32(&self, _values: &mut [f32]) -> Result<(), CollectiveError> {
        Ok(())
    }
}

/// Accumulates the wall time of `f` into `total` (the all-reduce time of a benchmark).
pub fn timed<T>(total: &std::cell::Cell<Duration>, f: impl FnOnce() -> T) -> T {
    let started = Instant::now();
    let out = f();
    total.set(total.get() + started.elapsed());
    out
}

#[cfg(feature = "mpi")]
pub use self::mpi_ranks::MpiCollective;

#[cfg(feature = "mpi")]
mod mpi_ranks {
    use super::{timed, Collective, CollectiveError};
    use mpi::collective::SystemOperation;
    use mpi::topology::SimpleCommunicator;
    use mpi::traits::*;
    use std::cell::Cell;
    use std::time::Duration;

    /// The ranks of `MPI_COMM_WORLD`. MPI is initialised once per process; dropping this
    /// finalises it, so it must live until the last all-reduce.
    pub struct MpiCollective {
        // Field order matters: the communicator goes before the universe finalises MPI.
        world: SimpleCommunicator,
        _universe: mpi::environment::Universe,
        spent: Cell<Duration>,
    }

    impl MpiCollective {
        /// Initialises MPI (once per process: a second call fails).
        pub fn init() -> Result<Self, CollectiveError> {
            let universe = mpi::initialize().ok_or_else(|| {
                CollectiveError("MPI is already initialised in this process".into())
            })?;
            Ok(Self {
                world: universe.world(),
                _universe: universe,
                spent: Cell::new(Duration::ZERO),
            })
        }
    }

    impl Collective for MpiCollective {
        fn rank(&self) -> usize {
            usize::try_from(self.world.rank()).unwrap_or(0)
        }

        fn size(&self) -> usize {
            usize::try_from(self.world.size()).unwrap_or(1)
        }

        fn all_reduce_sum_f64(&self, values: &mut [f64]) -> Result<(), CollectiveError> {
            if self.size() > 1 && !values.is_empty() {
                let send = values.to_vec();
                timed(&self.spent, || {
                    self.world
                        .all_reduce_into(&send[..], values, SystemOperation::sum())
                });
            }
            Ok(())
        }

        fn all_reduce_sum_f32(&self, values: &mut [f32]) -> Result<(), CollectiveError> {
            if self.size() > 1 && !values.is_empty() {
                let send = values.to_vec();
                timed(&self.spent, || {
                    self.world
                        .all_reduce_into(&send[..], values, SystemOperation::sum())
                });
            }
            Ok(())
        }

        fn reduce_time(&self) -> Duration {
            self.spent.get()
        }

        fn abort(&self, code: i32) {
            if self.size() > 1 {
                self.world.abort(code)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_single_process_sums_to_its_own_values_and_takes_the_whole_batch() {
        let mut a = [1.5f64, -2.0];
        let mut b = [0.25f32, 3.0];
        Single.all_reduce_sum_f64(&mut a).unwrap();
        Single.all_reduce_sum_f32(&mut b).unwrap();
        assert_eq!((a, b), ([1.5, -2.0], [0.25, 3.0]));
        assert_eq!(
            (Single.rank(), Single.size(), Single.is_root()),
            (0, 1, true)
        );
        assert_eq!(Single.slice(8), 0..8);
    }

    /// Ranks of a fake group of 3: the slices cover a batch once, in order.
    #[test]
    fn the_slices_of_the_ranks_cover_the_batch_in_order() {
        struct Of(usize, usize);
        impl Collective for Of {
            fn rank(&self) -> usize {
                self.0
            }
            fn size(&self) -> usize {
                self.1
            }
            fn all_reduce_sum_f64(&self, _: &mut [f64]) -> Result<(), CollectiveError> {
                Ok(())
            }
            fn all_reduce_sum_f32(&self, _: &mut [f32]) -> Result<(), CollectiveError> {
                Ok(())
            }
        }
        for n in [3, 4, 7, 8] {
            let covered: Vec<usize> = (0..3).flat_map(|r| Of(r, 3).slice(n)).collect();
            assert_eq!(covered, (0..n).collect::<Vec<_>>());
        }
        assert_eq!(Of(1, 2).slice(8), 4..8);
    }
}
