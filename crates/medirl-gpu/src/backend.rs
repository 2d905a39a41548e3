//! `GpuBackend`: the MDP operations of `medirl_core::Backend` as WGSL compute kernels.
//! Each operation records its whole loop into the pending encoder of the
//! [`Recorder`]; nothing is submitted until a tensor is downloaded (or
//! [`GpuBackend::flush`] is called), so a chain of operations is one submission.

use crate::context::{AdapterChoice, GpuContext, GpuCounters};
use crate::mdp::demonstration::DemonstrationKernels;
use crate::mdp::expected_visitation::ExpectedVisitation;
use crate::mdp::maxent_gradient::MaxentGradient;
use crate::mdp::reward_check::{RewardCheck, FLAG_LEN};
use crate::mdp::soft_value_iteration::{SoftValueIteration, SCORE_FIELDS};
use crate::mdp::GpuProblem;
use crate::nn::NnKernels;
use crate::pool::{BufferPool, PooledBuffer, TENSOR_USAGE};
use crate::recorder::{Recorder, Session};
use crate::tensor::GpuTensor;
use medirl_core::grid::MOVE_COUNT;
use medirl_core::mdp::DemonstrationScore;
use medirl_core::{Backend, BackendError, BackendInfo, ProblemSpec};
use std::collections::HashMap;
use std::sync::{Mutex, OnceLock};

pub struct GpuBackend {
    ctx: GpuContext,
    pool: BufferPool,
    soft_value_iteration: SoftValueIteration,
    expected_visitation: ExpectedVisitation,
    demonstration: DemonstrationKernels,
    maxent_gradient: MaxentGradient,
    pub(crate) reward_check: RewardCheck,
    /// The flags of the reward checks training steps recorded, by the reward's buffer,
    /// each read back with its step's scores.
    pub(crate) reward_flags: Mutex<HashMap<wgpu::Buffer, GpuTensor>>,
    recorder: Recorder,
    /// The network-layer kernels, compiled the first time a layer runs (`solve` needs none).
    nn: OnceLock<NnKernels>,
}

/// GPU time of the two long loops of one solve, from timestamp queries.
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct MdpGpuTimes {
    /// V_0 and all K sweeps.
    pub soft_value_iteration_ms: f64,
    /// D_0, all K forward steps and the length weighting.
    pub expected_visitation_ms: f64,
}

impl GpuBackend {
    /// Opens the adapter `choice` names (or the best one) and compiles every kernel.
    pub fn new(choice: &AdapterChoice) -> Result<Self, BackendError> {
        let ctx = GpuContext::new(choice)?;
        let device = &ctx.device;
        Ok(Self {
            soft_value_iteration: SoftValueIteration::new(device)?,
            expected_visitation: ExpectedVisitation::new(device)?,
            demonstration: DemonstrationKernels::new(device)?,
            maxent_gradient: MaxentGradient::new(device)?,
            reward_check: RewardCheck::new(device)?,
            reward_flags: Mutex::new(HashMap::new()),
            recorder: Recorder::default(),
            nn: OnceLock::new(),
            pool: BufferPool::default(),
            ctx,
        })
    }

    pub fn is_software(&self) -> bool {
        self.ctx.is_software()
    }

    pub fn context(&self) -> &GpuContext {
        &self.ctx
    }

    pub fn pool(&self) -> &BufferPool {
        &self.pool
    }

    /// A pooled tensor of `len` floats with undefined contents.
    pub fn tensor(&self, len: usize, label: &str) -> Result<GpuTensor, BackendError> {
        let buffer = self.buffer((len as u64) * 4, TENSOR_USAGE, label)?;
        Ok(GpuTensor { buffer, len })
    }

    /// A pooled buffer of `bytes` with `usage` and undefined contents.
    pub fn buffer(
        &self,
        bytes: u64,
        usage: wgpu::BufferUsages,
        label: &str,
    ) -> Result<PooledBuffer, BackendError> {
        if bytes > self.ctx.limits.max_buffer_size
            || bytes > self.ctx.limits.max_storage_buffer_binding_size
        {
            return Err(BackendError::OutOfMemory(format!(
                "{label}: {bytes} bytes exceed the adapter's buffer limit"
            )));
        }
        let scope = self
            .ctx
            .device
            .push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let buffer = self.pool.get(&self.ctx, bytes, usage, label);
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(BackendError::OutOfMemory(format!("{label}: {e}")));
        }
        Ok(buffer)
    }

    /// Writes `data` into `destination` from its start, ordered after all recorded work.
    pub fn write(&self, destination: &wgpu::Buffer, data: &[u8]) -> Result<(), BackendError> {
        self.recorder.upload(&self.ctx, destination, 0, data)
    }

    /// What the backend has asked of the device so far: submissions, buffers and bind
    /// groups created, bytes read back.
    pub fn counters(&self) -> GpuCounters {
        self.ctx.counters()
    }

    /// The network-layer kernels, compiling them on first use.
    pub(crate) fn nn_kernels(&self) -> Result<&NnKernels, BackendError> {
        if let Some(kernels) = self.nn.get() {
            return Ok(kernels);
        }
        let kernels = NnKernels::new(&self.ctx.device)?;
        // Another thread may have won the race; either set of kernels serves.
        let _ = self.nn.set(kernels);
        Ok(self.nn.get().expect("set above"))
    }

    /// Records into the pending encoder.
    pub(crate) fn record<R>(
        &self,
        record: impl FnOnce(&mut Session<'_>) -> R,
    ) -> Result<R, BackendError> {
        self.recorder.record(&self.ctx, record)
    }

    /// Submits everything recorded so far (without waiting for it).
    pub fn flush(&self) -> Result<(), BackendError> {
        self.recorder.flush(&self.ctx)
    }

    /// Submits everything recorded so far and waits until the device has done it.
    pub fn finish(&self) -> Result<(), BackendError> {
        self.flush()?;
        self.ctx.wait()
    }

    /// Copies the first bytes of each `(buffer, bytes)` into host memory, one after the
    /// other, with the pending work in one submission: the one place that waits.
    pub(crate) fn read_back(
        &self,
        sources: &[(&wgpu::Buffer, u64)],
    ) -> Result<Vec<u8>, BackendError> {
        let bytes: u64 = sources.iter().map(|(_, b)| b).sum();
        // MAP_READ buffers may only be COPY_DST, so results travel through a staging buffer.
        let staging = self.buffer(
            bytes,
            wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            "read-back staging",
        )?;
        self.record(|session| {
            let mut offset = 0;
            for (source, len) in sources {
                session
                    .encoder
                    .copy_buffer_to_buffer(source, 0, staging.buffer(), offset, *len);
                offset += len;
            }
        })?;
        self.flush()?;
        self.ctx.count_read_back(bytes);
        let slice = staging.buffer().slice(..bytes);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        self.ctx.wait()?;
        rx.recv()
            .map_err(|_| BackendError::Device("read-back was never answered".into()))?
            .map_err(|e| BackendError::Device(format!("mapping the read-back buffer: {e}")))?;
        let bytes = {
            let view = slice
                .get_mapped_range()
                .map_err(|e| BackendError::Device(format!("reading the mapped range: {e}")))?;
            view.to_vec()
        };
        staging.buffer().unmap();
        Ok(bytes)
    }

    /// Runs the VI and forward-pass loops under timestamp queries and returns their GPU
    /// times, or `None` when the adapter has no timestamp queries.
    pub fn profile_mdp(
        &self,
        problem: &GpuProblem,
        reward: &GpuTensor,
    ) -> Result<Option<MdpGpuTimes>, BackendError> {
        if !self.ctx.timestamps {
            return Ok(None);
        }
        let queries = self.ctx.device.create_query_set(&wgpu::QuerySetDescriptor {
            label: Some("mdp timestamps"),
            ty: wgpu::QueryType::Timestamp,
            count: 4,
        });
        let resolved = self.ctx.create_buffer(&wgpu::BufferDescriptor {
            label: Some("mdp timestamps resolved"),
            size: 32,
            usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        });
        let len = problem.spec.grid_len();
        let (a, b) = (self.tensor(len, "values a")?, self.tensor(len, "values b")?);
        let policy = self.tensor(len * MOVE_COUNT, "policy")?;
        let visitation = self.tensor(len, "expected visitation")?;
        let inflow = self.tensor(len * MOVE_COUNT, "inflow policy")?;
        self.record(|session| {
            let in_a: bool = self.soft_value_iteration.record_values(
                session,
                problem,
                reward,
                &a,
                &b,
                Some(wgpu::ComputePassTimestampWrites {
                    query_set: &queries,
                    beginning_of_pass_write_index: Some(0),
                    end_of_pass_write_index: Some(1),
                }),
            );
            let values = if in_a { &a } else { &b };
            self.soft_value_iteration
                .record_policy(session, problem, reward, values, &policy);
            self.expected_visitation.record(
                session,
                problem,
                &policy,
                &a,
                &b,
                &visitation,
                &inflow,
                Some(wgpu::ComputePassTimestampWrites {
                    query_set: &queries,
                    beginning_of_pass_write_index: Some(2),
                    end_of_pass_write_index: Some(3),
                }),
            );
            session
                .encoder
                .resolve_query_set(&queries, 0..4, &resolved, 0);
        })?;
        let raw = self.read_back(&[(&resolved, 32)])?;
        let ticks: &[u64] = bytemuck::cast_slice(&raw);
        let ns_per_tick = self.ctx.queue.get_timestamp_period() as f64;
        let ms = |begin: u64, end: u64| end.saturating_sub(begin) as f64 * ns_per_tick / 1e6;
        Ok(Some(MdpGpuTimes {
            soft_value_iteration_ms: ms(ticks[0], ticks[1]),
            expected_visitation_ms: ms(ticks[2], ticks[3]),
        }))
    }
}

impl GpuBackend {
    /// The demonstrations' scores and, when given, a reward check's flag, read back
    /// together.
    pub(crate) fn scores_and_flag(
        &self,
        problem: &GpuProblem,
        reward: &GpuTensor,
        values: &GpuTensor,
        flag: Option<&GpuTensor>,
    ) -> Result<(Vec<DemonstrationScore>, Option<[u32; FLAG_LEN]>), BackendError> {
        if !problem.spec.has_demonstrations() {
            return Err(BackendError::NoDemonstration("demonstration scores"));
        }
        problem.check_grid("reward", reward)?;
        problem.check_grid("values", values)?;
        let scores = self.tensor(problem.spec.maps() * SCORE_FIELDS, "demonstration scores")?;
        self.record(|session| {
            self.soft_value_iteration
                .record_scores(session, problem, reward, values, &scores)
        })?;
        let score_bytes = scores.len() as u64 * 4;
        let mut sources = vec![(scores.buffer(), score_bytes)];
        if let Some(flag) = flag {
            sources.push((flag.buffer(), FLAG_LEN as u64 * 4));
        }
        let bytes = self.read_back(&sources)?;
        let (score_bytes, flag_bytes) = bytes.split_at(score_bytes as usize);
        let host: &[f32] = bytemuck::cast_slice(score_bytes);
        let flag = flag.map(|_| {
            let words: &[u32] = bytemuck::cast_slice(flag_bytes);
            [words[0], words[1]]
        });
        let scores = host
            .chunks(SCORE_FIELDS)
            .map(|s| {
                let impossible = s[2] > 0.0;
                DemonstrationScore {
                    log_likelihood: if impossible {
                        f64::NEG_INFINITY
                    } else {
                        s[0] as f64
                    },
                    nll: if impossible {
                        f64::INFINITY
                    } else {
                        s[1] as f64
                    },
                }
            })
            .collect();
        Ok((scores, flag))
    }
}

impl Backend for GpuBackend {
    type Tensor = GpuTensor;
    type Problem = GpuProblem;

    fn info(&self) -> BackendInfo {
        BackendInfo {
            backend: "gpu".into(),
            adapter: self.ctx.adapter_description(),
        }
    }

    fn prepare(&self, spec: &ProblemSpec) -> Result<GpuProblem, BackendError> {
        let problem = GpuProblem::new(self, spec)?;
        self.ctx.check()?;
        Ok(problem)
    }

    fn upload(&self, data: &[f32]) -> Result<GpuTensor, BackendError> {
        let tensor = self.tensor(data.len(), "upload")?;
        self.write(tensor.buffer(), bytemuck::cast_slice(data))?;
        self.ctx.check()?;
        Ok(tensor)
    }

    fn download(&self, tensor: &GpuTensor) -> Result<Vec<f32>, BackendError> {
        if tensor.is_empty() {
            return Ok(Vec::new());
        }
        let bytes = self.read_back(&[(tensor.buffer(), tensor.len() as u64 * 4)])?;
        Ok(bytemuck::cast_slice(&bytes).to_vec())
    }

    fn soft_value_iteration(
        &self,
        problem: &GpuProblem,
        reward: &GpuTensor,
    ) -> Result<GpuTensor, BackendError> {
        problem.check_grid("reward", reward)?;
        let len = problem.spec.grid_len();
        let (a, b) = (self.tensor(len, "values a")?, self.tensor(len, "values b")?);
        let in_a = self.record(|session| {
            self.soft_value_iteration
                .record_values(session, problem, reward, &a, &b, None)
        })?;
        // The other buffer returns to the pool; later submissions are ordered after this one.
        Ok(if in_a { a } else { b })
    }

    fn policy(
        &self,
        problem: &GpuProblem,
        reward: &GpuTensor,
        values: &GpuTensor,
    ) -> Result<GpuTensor, BackendError> {
        problem.check_grid("reward", reward)?;
        problem.check_grid("values", values)?;
        let policy = self.tensor(problem.spec.grid_len() * MOVE_COUNT, "policy")?;
        self.record(|session| {
            self.soft_value_iteration
                .record_policy(session, problem, reward, values, &policy);
        })?;
        Ok(policy)
    }

    fn expected_visitation(
        &self,
        problem: &GpuProblem,
        policy: &GpuTensor,
    ) -> Result<GpuTensor, BackendError> {
        let len = problem.spec.grid_len();
        policy.check_len("policy", len * MOVE_COUNT)?;
        let (a, b) = (self.tensor(len, "mass a")?, self.tensor(len, "mass b")?);
        let visitation = self.tensor(len, "expected visitation")?;
        let inflow = self.tensor(len * MOVE_COUNT, "inflow policy")?;
        self.record(|session| {
            self.expected_visitation.record(
                session,
                problem,
                policy,
                &a,
                &b,
                &visitation,
                &inflow,
                None,
            );
        })?;
        Ok(visitation)
    }

    fn demonstration_visitation(&self, problem: &GpuProblem) -> Result<GpuTensor, BackendError> {
        if !problem.spec.has_demonstrations() {
            return Err(BackendError::NoDemonstration("demonstration visitation"));
        }
        let out = self.tensor(problem.spec.grid_len(), "demonstration visitation")?;
        self.record(|session| {
            self.demonstration.record_visitation(session, problem, &out);
        })?;
        Ok(out)
    }

    fn demonstration_scores(
        &self,
        problem: &GpuProblem,
        reward: &GpuTensor,
        values: &GpuTensor,
    ) -> Result<Vec<DemonstrationScore>, BackendError> {
        if !problem.spec.has_demonstrations() {
            return Err(BackendError::NoDemonstration("demonstration scores"));
        }
        problem.check_grid("reward", reward)?;
        problem.check_grid("values", values)?;
        let (scores, _) = self.scores_and_flag(problem, reward, values, None)?;
        Ok(scores)
    }

    fn maxent_gradient(
        &self,
        demonstration_visitation: &GpuTensor,
        expected_visitation: &GpuTensor,
    ) -> Result<GpuTensor, BackendError> {
        expected_visitation.check_len("expected visitation", demonstration_visitation.len())?;
        let gradient = self.tensor(demonstration_visitation.len(), "maxent gradient")?;
        self.record(|session| {
            self.maxent_gradient.record(
                session,
                demonstration_visitation,
                expected_visitation,
                &gradient,
            );
        })?;
        Ok(gradient)
    }
}
