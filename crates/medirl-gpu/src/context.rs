//! The headless compute context: which adapter, the device and queue, and how device
//! errors become `BackendError`s instead of panics.

use medirl_core::BackendError;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

/// What the backend has asked of the device so far, counted where it asks: every queue
/// submission, every buffer and bind group it creates, every byte it maps back to the host.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct GpuCounters {
    pub submissions: u64,
    pub buffers_created: u64,
    pub bind_groups_created: u64,
    pub bytes_read_back: u64,
}

impl GpuCounters {
    /// What happened between `earlier` and `self`.
    pub fn since(&self, earlier: &GpuCounters) -> GpuCounters {
        GpuCounters {
            submissions: self.submissions - earlier.submissions,
            buffers_created: self.buffers_created - earlier.buffers_created,
            bind_groups_created: self.bind_groups_created - earlier.bind_groups_created,
            bytes_read_back: self.bytes_read_back - earlier.bytes_read_back,
        }
    }
}

#[derive(Default)]
struct Counters {
    submissions: AtomicU64,
    buffers_created: AtomicU64,
    bind_groups_created: AtomicU64,
    bytes_read_back: AtomicU64,
}

/// Which adapter the user asked for: a name substring (`--adapter` or `MEDIRL_ADAPTER`),
/// or none for the default ranking (discrete, integrated, virtual, then software).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct AdapterChoice {
    pub name: Option<String>,
    /// The index-th of the adapters of the best kind and API (after the name filter), in
    /// the order the system lists them: one GPU per rank of a distributed run on a machine
    /// with several (`--adapter-per-rank`).
    pub index: Option<usize>,
}

impl AdapterChoice {
    /// The flag wins over the `MEDIRL_ADAPTER` environment variable.
    pub fn from_flag_or_env(flag: Option<&str>) -> Self {
        let name = flag
            .map(str::to_owned)
            .or_else(|| std::env::var("MEDIRL_ADAPTER").ok())
            .filter(|s| !s.trim().is_empty());
        Self { name, index: None }
    }

    /// The same choice, narrowed to the `index`-th adapter.
    pub fn nth(self, index: usize) -> Self {
        Self {
            index: Some(index),
            ..self
        }
    }

    pub fn is_explicit(&self) -> bool {
        self.name.is_some() || self.index.is_some()
    }
}

/// Device, queue and what we learned about the adapter, kept together.
pub struct GpuContext {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub info: wgpu::AdapterInfo,
    pub limits: wgpu::Limits,
    /// Timestamp queries were requested (the adapter has them).
    pub timestamps: bool,
    /// Errors the device reported outside an error scope, kept for the next check.
    errors: Arc<Mutex<Vec<String>>>,
    counters: Counters,
}

fn rank(info: &wgpu::AdapterInfo) -> (u8, u8) {
    let kind = match info.device_type {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Cpu => 3,
        wgpu::DeviceType::Other => 4,
    };
    // Native compute APIs before GL, whose compute support is the narrowest.
    let api = match info.backend {
        wgpu::Backend::Vulkan | wgpu::Backend::Metal | wgpu::Backend::Dx12 => 0,
        _ => 1,
    };
    (kind, api)
}

fn describe(info: &wgpu::AdapterInfo) -> String {
    format!("{} ({:?}, {:?})", info.name, info.backend, info.device_type)
}

const NO_ADAPTER_HELP: &str = "no GPU adapter found. For the software adapter on Debian/Ubuntu \
install Mesa's Vulkan drivers (`apt-get install mesa-vulkan-drivers`); on a GPU machine \
install the vendor's Vulkan driver; or use --backend cpu";

impl GpuContext {
    /// Picks an adapter as [`AdapterChoice`] says and opens a device with the adapter's own
    /// limits (wgpu's defaults are WebGPU's minimums, too small for batches of maps).
    pub fn new(choice: &AdapterChoice) -> Result<Self, BackendError> {
        let instance =
            wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        let adapters = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::all()));
        let adapter = match (&choice.name, choice.index) {
            (name, Some(index)) => {
                let needle = name.as_deref().unwrap_or("").to_lowercase();
                let mut matching: Vec<_> = adapters
                    .iter()
                    .filter(|a| a.get_info().name.to_lowercase().contains(&needle))
                    .collect();
                // Stable: equal adapters keep the system's order, so rank k gets GPU k.
                matching.sort_by_key(|a| rank(&a.get_info()));
                let best = matching.first().map(|a| rank(&a.get_info()));
                matching.retain(|a| Some(rank(&a.get_info())) == best);
                match matching.get(index) {
                    Some(a) => (*a).clone(),
                    None => {
                        let names: Vec<_> =
                            matching.iter().map(|a| describe(&a.get_info())).collect();
                        return Err(BackendError::Unavailable(format!(
                            "no adapter {index} (counting from 0){}: {} available{}",
                            name.as_ref()
                                .map_or(String::new(), |n| format!(" matching '{n}'")),
                            names.len(),
                            if names.is_empty() {
                                String::new()
                            } else {
                                format!(" ({})", names.join("; "))
                            }
                        )));
                    }
                }
            }
            (name, None) => match name {
                Some(name) => {
                    let needle = name.to_lowercase();
                    let mut matching: Vec<_> = adapters
                        .iter()
                        .filter(|a| a.get_info().name.to_lowercase().contains(&needle))
                        .collect();
                    matching.sort_by_key(|a| rank(&a.get_info()));
                    match matching.first() {
                        Some(a) => (*a).clone(),
                        None => {
                            let names: Vec<_> =
                                adapters.iter().map(|a| describe(&a.get_info())).collect();
                            return Err(BackendError::Unavailable(format!(
                                "no adapter matches '{name}'; available: {}",
                                if names.is_empty() {
                                    "none".to_string()
                                } else {
                                    names.join("; ")
                                }
                            )));
                        }
                    }
                }
                None => adapters
                    .iter()
                    .min_by_key(|a| rank(&a.get_info()))
                    .cloned()
                    .ok_or_else(|| BackendError::Unavailable(NO_ADAPTER_HELP.into()))?,
            },
        };
        let info = adapter.get_info();
        if info.device_type == wgpu::DeviceType::Cpu && !choice.is_explicit() {
            eprintln!(
                "warning: using the software adapter {} — no hardware GPU was found",
                describe(&info)
            );
        }
        let downlevel = adapter.get_downlevel_capabilities();
        if !downlevel
            .flags
            .contains(wgpu::DownlevelFlags::COMPUTE_SHADERS)
        {
            return Err(BackendError::Unavailable(format!(
                "adapter {} has no compute shaders",
                describe(&info)
            )));
        }
        let limits = adapter.limits();
        let timestamps = adapter.features().contains(wgpu::Features::TIMESTAMP_QUERY);
        let required_features = if timestamps {
            wgpu::Features::TIMESTAMP_QUERY
        } else {
            wgpu::Features::empty()
        };
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("medirl"),
            required_features,
            required_limits: limits.clone(),
            memory_hints: wgpu::MemoryHints::Performance,
            ..Default::default()
        }))
        .map_err(|e| {
            BackendError::Unavailable(format!("cannot open a device on {}: {e}", describe(&info)))
        })?;
        let errors = Arc::new(Mutex::new(Vec::new()));
        // Uncaptured errors would otherwise panic; keep them and report at the next check.
        let sink = errors.clone();
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            if let Ok(mut v) = sink.lock() {
                v.push(e.to_string());
            }
        }));
        let lost = errors.clone();
        device.set_device_lost_callback(move |reason, message| {
            if let Ok(mut v) = lost.lock() {
                v.push(format!("device lost ({reason:?}): {message}"));
            }
        });
        Ok(Self {
            device,
            queue,
            info,
            limits,
            timestamps,
            errors,
            counters: Counters::default(),
        })
    }

    /// The adapter as it appears in outputs: name, API and kind.
    pub fn adapter_description(&self) -> String {
        describe(&self.info)
    }

    pub fn is_software(&self) -> bool {
        self.info.device_type == wgpu::DeviceType::Cpu
    }

    /// Turns any error the device reported since the last check into a `BackendError`.
    pub fn check(&self) -> Result<(), BackendError> {
        let mut errors = self
            .errors
            .lock()
            .map_err(|_| BackendError::Device("error log poisoned by a panicking thread".into()))?;
        if errors.is_empty() {
            return Ok(());
        }
        let message = errors.join("; ");
        errors.clear();
        if message.to_lowercase().contains("out of memory") {
            Err(BackendError::OutOfMemory(message))
        } else {
            Err(BackendError::Device(message))
        }
    }

    /// Blocks until the queue is idle; the only place the host waits for the device.
    pub fn wait(&self) -> Result<(), BackendError> {
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| BackendError::Device(format!("waiting for the device: {e}")))?;
        self.check()
    }

    /// The counts so far.
    pub fn counters(&self) -> GpuCounters {
        let c = &self.counters;
        GpuCounters {
            submissions: c.submissions.load(Ordering::Relaxed),
            buffers_created: c.buffers_created.load(Ordering::Relaxed),
            bind_groups_created: c.bind_groups_created.load(Ordering::Relaxed),
            bytes_read_back: c.bytes_read_back.load(Ordering::Relaxed),
        }
    }

    /// Creates a buffer: every buffer of the backend is made here, and counted.
    pub fn create_buffer(&self, descriptor: &wgpu::BufferDescriptor<'_>) -> wgpu::Buffer {
        self.counters
            .buffers_created
            .fetch_add(1, Ordering::Relaxed);
        self.device.create_buffer(descriptor)
    }

    /// Submits recorded commands: every submission of the backend goes through here.
    pub fn submit(&self, commands: wgpu::CommandBuffer) -> Result<(), BackendError> {
        self.counters.submissions.fetch_add(1, Ordering::Relaxed);
        self.queue.submit([commands]);
        self.check()
    }

    /// Counts `bytes` mapped back to the host.
    pub(crate) fn count_read_back(&self, bytes: u64) {
        self.counters
            .bytes_read_back
            .fetch_add(bytes, Ordering::Relaxed);
    }

    /// A bind group for `pipeline`'s group 0 from `(binding, buffer range)` pairs.
    pub fn bind(
        &self,
        pipeline: &wgpu::ComputePipeline,
        label: &str,
        entries: &[(u32, wgpu::BindingResource<'_>)],
    ) -> wgpu::BindGroup {
        let entries: Vec<_> = entries
            .iter()
            .map(|(binding, resource)| wgpu::BindGroupEntry {
                binding: *binding,
                resource: resource.clone(),
            })
            .collect();
        self.counters
            .bind_groups_created
            .fetch_add(1, Ordering::Relaxed);
        self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some(label),
            layout: &pipeline.get_bind_group_layout(0),
            entries: &entries,
        })
    }
}
