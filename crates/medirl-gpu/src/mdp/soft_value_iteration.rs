//! Host side of `shaders/mdp/soft_value_iteration.wgsl`: V_0, K sweeps ping-ponging
//! between two buffers inside one compute pass, the policy from V_K, and the
//! demonstrations' scores from V_K.

use super::GpuProblem;
use crate::recorder::Session;
use crate::shaders;
use crate::tensor::GpuTensor;
use medirl_core::BackendError;

pub struct SoftValueIteration {
    initialise: wgpu::ComputePipeline,
    sweep: wgpu::ComputePipeline,
    policy: wgpu::ComputePipeline,
    score: wgpu::ComputePipeline,
}

/// Floats per map in the scores buffer: log-likelihood, NLL, moves with π = 0.
pub const SCORE_FIELDS: usize = 3;

impl SoftValueIteration {
    pub fn new(device: &wgpu::Device) -> Result<Self, BackendError> {
        let module = shaders::compile(
            device,
            "soft_value_iteration.wgsl",
            shaders::soft_value_iteration(),
        )?;
        Ok(Self {
            initialise: shaders::pipeline(device, &module, "svi initialise", "initialise")?,
            sweep: shaders::pipeline(device, &module, "svi sweep", "sweep")?,
            policy: shaders::pipeline(device, &module, "svi policy", "policy")?,
            score: shaders::pipeline(device, &module, "demo score", "score")?,
        })
    }

    /// Records V_0 into `a` and K sweeps alternating a→b, b→a, all in one pass with no
    /// host round trip. Returns true when V_K ends in `a` (K even).
    #[allow(clippy::too_many_arguments)]
    pub fn record_values(
        &self,
        session: &mut Session<'_>,
        problem: &GpuProblem,
        reward: &GpuTensor,
        a: &GpuTensor,
        b: &GpuTensor,
        timestamp_writes: Option<wgpu::ComputePassTimestampWrites<'_>>,
    ) -> bool {
        let init = session.bind(
            &self.initialise,
            "svi initialise",
            &[
                (0, problem.params.buffer().as_entire_buffer_binding()),
                (1, problem.tasks.buffer().as_entire_buffer_binding()),
                (4, a.binding()),
            ],
        );
        let mut sweep = |from: &GpuTensor, to: &GpuTensor| {
            session.bind(
                &self.sweep,
                "svi sweep",
                &[
                    (0, problem.params.buffer().as_entire_buffer_binding()),
                    (1, problem.tasks.buffer().as_entire_buffer_binding()),
                    (2, reward.binding()),
                    (3, from.binding()),
                    (4, to.binding()),
                ],
            )
        };
        let a_to_b = sweep(a, b);
        let b_to_a = sweep(b, a);
        let (x, y, z) = problem.cell_workgroups();
        let mut pass = session
            .encoder
            .begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("soft value iteration"),
                timestamp_writes,
            });
        pass.set_pipeline(&self.initialise);
        pass.set_bind_group(0, &init, &[]);
        pass.dispatch_workgroups(x, y, z);
        // wgpu orders the dispatches of one pass and inserts the storage barriers between them.
        pass.set_pipeline(&self.sweep);
        let (strip_x, strip_y) = problem.strip_workgroups();
        let iterations = problem.spec.iterations();
        for k in 0..iterations {
            pass.set_bind_group(0, if k % 2 == 0 { &a_to_b } else { &b_to_a }, &[]);
            pass.dispatch_workgroups(strip_x, strip_y, 1);
        }
        iterations.is_multiple_of(2)
    }

    /// Records π from V_K into `policy` (`[map][row][col][move]`).
    pub fn record_policy(
        &self,
        session: &mut Session<'_>,
        problem: &GpuProblem,
        reward: &GpuTensor,
        values: &GpuTensor,
        policy: &GpuTensor,
    ) {
        let group = session.bind(
            &self.policy,
            "svi policy",
            &[
                (0, problem.params.buffer().as_entire_buffer_binding()),
                (1, problem.tasks.buffer().as_entire_buffer_binding()),
                (2, reward.binding()),
                (3, values.binding()),
                (5, policy.binding()),
            ],
        );
        let (x, y, z) = problem.cell_workgroups();
        let mut pass = session
            .encoder
            .begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("policy"),
                timestamp_writes: None,
            });
        pass.set_pipeline(&self.policy);
        pass.set_bind_group(0, &group, &[]);
        pass.dispatch_workgroups(x, y, z);
    }

    /// Records the scores of every map into `scores` ([`SCORE_FIELDS`] floats per map),
    /// from the reward and `V_K`.
    pub fn record_scores(
        &self,
        session: &mut Session<'_>,
        problem: &GpuProblem,
        reward: &GpuTensor,
        values: &GpuTensor,
        scores: &GpuTensor,
    ) {
        let group = session.bind(
            &self.score,
            "demo score",
            &[
                (0, problem.params.buffer().as_entire_buffer_binding()),
                (1, problem.tasks.buffer().as_entire_buffer_binding()),
                (2, reward.binding()),
                (3, values.binding()),
                (6, problem.demo_states.buffer().as_entire_buffer_binding()),
                (7, problem.demo_moves.buffer().as_entire_buffer_binding()),
                (8, scores.binding()),
            ],
        );
        let mut pass = session
            .encoder
            .begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("demonstration score"),
                timestamp_writes: None,
            });
        pass.set_pipeline(&self.score);
        pass.set_bind_group(0, &group, &[]);
        pass.dispatch_workgroups((problem.spec.maps() as u32).div_ceil(64), 1, 1);
    }
}
