//! The one place that talks to the adapter: instance, adapter, device, error scope.
//!
//! Everything runs against WebGPU's default limits (lowered where an adapter offers less), so the same
//! code fits lavapipe natively and the browser's WebGPU (SwiftShader included). The batch and chunk sizes
//! follow the limits the device was opened with; a device that runs out of memory halves them.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use thiserror::Error;

/// Why a GPU context could not be made or a GPU command failed.
#[derive(Debug, Error)]
pub enum GpuError {
    /// No adapter at all: natively a missing Vulkan driver, in the browser no WebGPU.
    #[error(
        "no GPU adapter found ({0}). Natively install a Vulkan driver (Debian: apt-get install mesa-vulkan-drivers \
         gives the lavapipe software rasterizer); in a browser enable WebGPU (Chrome/Edge 113+, or \
         --enable-unsafe-webgpu for headless Chromium)"
    )]
    NoAdapter(String),
    /// The adapter refused a device with the limits asked for.
    #[error("the GPU adapter refused a device: {0}")]
    Device(String),
    /// A validation or out-of-memory error reported by wgpu.
    #[error("GPU command failed: {0}")]
    Command(String),
    /// Mapping a buffer for readback failed.
    #[error("reading a GPU buffer back failed: {0}")]
    Readback(String),
    /// The request does not fit the device limits.
    #[error("{0}")]
    Limits(String),
    /// An allocation or a command found no memory left on the device.
    #[error("the GPU ran out of memory: {0}")]
    OutOfMemory(String),
    /// The device was lost, or reported an error outside a checked command: nothing it does after
    /// that can be trusted.
    #[error("{0}")]
    Fault(String),
}

/// The first loss or unchecked error a device reported.
type Fault = Arc<Mutex<Option<String>>>;

/// `what` on one line: wgpu's messages span several.
fn one_line(what: &str) -> String {
    what.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// Keeps `what` unless a fault is kept already.
fn record(fault: &Fault, what: String) {
    if let Ok(mut f) = fault.lock() {
        f.get_or_insert_with(|| one_line(&what));
    }
}

/// Bytes of one atlas texture a batch may take at first: keeps a batch's render targets well inside
/// what a browser tab (and lavapipe) can allocate.
const BATCH_BYTES: u64 = 128 << 20;

/// Each named limit of `limits` that fails its bound, said as "NAME is HAVE (the kernels need at least
/// NEED)".
macro_rules! short_of {
    ($limits:expr; $($field:ident $op:tt $need:expr),* $(,)?) => {{
        let mut short = Vec::new();
        $(
            let have = u64::from($limits.$field);
            if !(have $op $need) {
                let bound = if stringify!($op) == ">=" { "at least" } else { "at most" };
                short.push(format!("{} is {have} (the kernels need {bound} {})", stringify!($field), $need));
            }
        )*
        short
    }};
}

/// Fails, naming every limit that is short, where `limits` cannot run the shaders in `shaders/` with their
/// bind group layouts: workgroups of 256 invocations (16 x 16 tiles), the backward pass's 256 x 12 f32
/// of workgroup memory, 7 storage buffers in the MS-SSIM kernels, the raster's 1024 poses of uniforms,
/// two colour attachments of `Rgba32Float`, 256-byte uniform slots. The sizes of images, buffers and
/// batches are planned from the limits later, where they are known.
fn check_needs(limits: &wgpu::Limits) -> Result<(), GpuError> {
    let short = short_of!(limits;
        max_compute_invocations_per_workgroup >= 256,
        max_compute_workgroup_size_x >= 256,
        max_compute_workgroup_size_y >= 16,
        max_compute_workgroup_storage_size >= 256 * 12 * 4,
        max_storage_buffers_per_shader_stage >= 7,
        max_bind_groups >= 2,
        max_uniform_buffer_binding_size >= 64 << 10,
        max_color_attachments >= 2,
        max_color_attachment_bytes_per_sample >= 32,
        min_uniform_buffer_offset_alignment <= 256,
        min_storage_buffer_offset_alignment <= 256,
    );
    if short.is_empty() {
        return Ok(());
    }
    Err(GpuError::Limits(format!(
        "the GPU device cannot run refpose's kernels: {}",
        short.join(", ")
    )))
}

/// A device and queue with the limits the code was written for.
#[derive(Debug, Clone)]
pub struct GpuContext {
    /// The logical device.
    pub device: wgpu::Device,
    /// Its queue.
    pub queue: wgpu::Queue,
    /// What the adapter says about itself (name, backend, device type).
    pub adapter_info: wgpu::AdapterInfo,
    /// The limits the device was created with: WebGPU's defaults, or less where the adapter (or
    /// [`GpuContext::with_limits`]) asked for less.
    pub limits: wgpu::Limits,
    /// Set when the device is lost or reports an error no error scope caught (wgpu's default handler
    /// would panic).
    fault: Fault,
    /// Bytes of one atlas texture a batch may take: halved each time the device runs out of memory, so
    /// that later scorers on this device start at what fitted.
    batch_bytes: Arc<AtomicU64>,
    /// The last time a batch was shrunk since [`GpuContext::take_memory_note`] was called, and why.
    shrunk: Arc<Mutex<Option<String>>>,
    /// Render targets above this many bytes are refused as out of memory (see [`GpuContext::limit_memory`]).
    memory: Option<u64>,
}

impl GpuContext {
    /// Finds an adapter (Vulkan natively, WebGPU on wasm32) and opens a device with WebGPU's default
    /// limits, or the adapter's where they are lower.
    pub async fn new() -> Result<Self, GpuError> {
        Self::with_limits(wgpu::Limits::default()).await
    }

    /// [`GpuContext::new`] with at most `limits` (a smaller device, as the fault tests make one): the
    /// batches and chunks fit whatever the device is opened with; limits the kernels cannot do with less
    /// of fail here, naming each.
    pub async fn with_limits(limits: wgpu::Limits) -> Result<Self, GpuError> {
        let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
        desc.backends = if cfg!(target_arch = "wasm32") {
            wgpu::Backends::BROWSER_WEBGPU
        } else {
            wgpu::Backends::VULKAN
        };
        let instance = wgpu::Instance::new(desc);
        let adapter = instance
            .request_adapter(&wgpu::RequestAdapterOptions {
                power_preference: wgpu::PowerPreference::HighPerformance,
                force_fallback_adapter: false,
                compatible_surface: None,
                ..Default::default()
            })
            .await
            .map_err(|e| GpuError::NoAdapter(e.to_string()))?;
        let limits = limits.or_worse_values_from(&adapter.limits());
        check_needs(&limits)?;
        let (device, queue) = adapter
            .request_device(&wgpu::DeviceDescriptor {
                label: Some("refpose"),
                required_features: wgpu::Features::empty(),
                required_limits: limits.clone(),
                experimental_features: wgpu::ExperimentalFeatures::disabled(),
                memory_hints: wgpu::MemoryHints::Performance,
                trace: wgpu::Trace::Off,
            })
            .await
            .map_err(|e| GpuError::Device(e.to_string()))?;
        let fault = Fault::default();
        let lost = Arc::clone(&fault);
        device.set_device_lost_callback(move |reason, message| {
            record(
                &lost,
                format!("the GPU device was lost ({reason:?}: {message})"),
            );
        });
        let unchecked = Arc::clone(&fault);
        device.on_uncaptured_error(Arc::new(move |e| {
            record(&unchecked, format!("the GPU reported an error: {e}"));
        }));
        Ok(Self {
            device,
            queue,
            adapter_info: adapter.get_info(),
            limits,
            fault,
            batch_bytes: Arc::new(AtomicU64::new(BATCH_BYTES)),
            shrunk: Arc::default(),
            memory: None,
        })
    }

    /// This context as if its device held only `bytes` for one batch's render targets: larger ones are
    /// refused as out of memory. Neither lavapipe nor SwiftShader can be made to run out of memory, so
    /// this is how the tests (and the tab's `?fault=gpu-oom`) reach the scorer's shrink-and-retry.
    pub fn limit_memory(mut self, bytes: u64) -> Self {
        self.memory = Some(bytes);
        self
    }

    /// Refuses `bytes` of render targets where [`GpuContext::limit_memory`] says they do not fit.
    pub(crate) fn reserve(&self, bytes: u64) -> Result<(), GpuError> {
        match self.memory {
            Some(cap) if bytes > cap => Err(GpuError::OutOfMemory(format!(
                "{:.1} MiB of render targets, more than the {:.1} MiB this device was limited to",
                bytes as f64 / 1048576.0,
                cap as f64 / 1048576.0
            ))),
            _ => Ok(()),
        }
    }

    /// Bytes of one atlas texture a batch may take now.
    pub(crate) fn batch_bytes(&self) -> u64 {
        self.batch_bytes.load(Ordering::Relaxed)
    }

    /// After `why`, an out-of-memory error for a batch of `tiles` renders of `tile_bytes` each in the
    /// atlas: halves the batch budget and says so in [`GpuContext::take_memory_note`]; fails with `why`
    /// when a batch is one render already.
    pub(crate) fn shrink_batches(
        &self,
        tiles: u32,
        tile_bytes: u64,
        why: &str,
    ) -> Result<(), GpuError> {
        if tiles <= 1 {
            return Err(GpuError::OutOfMemory(why.to_string()));
        }
        self.batch_bytes
            .store(u64::from(tiles) * tile_bytes / 2, Ordering::Relaxed);
        if let Ok(mut s) = self.shrunk.lock() {
            *s = Some(format!(
                "the GPU ran out of memory for {tiles} renders at once ({}); it scored them {} at a time",
                one_line(why),
                tiles / 2
            ));
        }
        Ok(())
    }

    /// Why batches became smaller than planned since the last call, when the device ran out of memory on
    /// the way: each estimate takes the note of its own run.
    pub fn take_memory_note(&self) -> Option<String> {
        self.shrunk.lock().ok().and_then(|mut s| s.take())
    }

    /// Fails once the device is lost or has reported an error outside a checked command.
    pub fn check(&self) -> Result<(), GpuError> {
        match self.fault.lock().ok().and_then(|f| f.clone()) {
            Some(what) => Err(GpuError::Fault(what)),
            None => Ok(()),
        }
    }

    /// A buffer holding `contents` (padded to 4 bytes), written through the queue: unlike wgpu's
    /// `create_buffer_init`, which panics when the device is lost, a lost device only reports it.
    pub fn buffer_with(
        &self,
        label: &str,
        contents: &[u8],
        usage: wgpu::BufferUsages,
    ) -> wgpu::Buffer {
        let mut bytes = contents.to_vec();
        bytes.resize(contents.len().next_multiple_of(4), 0);
        let buffer = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: bytes.len() as u64,
            usage: usage | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        self.queue.write_buffer(&buffer, 0, &bytes);
        buffer
    }

    /// Blocking constructor for the CLI and native tests.
    #[cfg(not(target_arch = "wasm32"))]
    pub fn new_blocking() -> Result<Self, GpuError> {
        pollster::block_on(Self::new())
    }

    /// Resolves when all submitted work has finished (natively a blocking poll; on the web a callback).
    pub async fn wait_idle(&self) -> Result<(), GpuError> {
        let (tx, rx) = futures_channel::oneshot::channel();
        self.queue.on_submitted_work_done(move || {
            // A dropped receiver means nobody waits any more.
            let _ = tx.send(());
        });
        self.drive()?;
        rx.await
            .map_err(|_| GpuError::Command("the device was lost".into()))
    }

    /// Natively, blocks until submitted work is done so that pending callbacks fire; on the web the
    /// browser fires them from its event loop and this does nothing.
    pub fn drive(&self) -> Result<(), GpuError> {
        #[cfg(not(target_arch = "wasm32"))]
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| GpuError::Command(e.to_string()))?;
        Ok(())
    }

    /// One line that says which adapter runs the work, for logs and benchmark reports.
    pub fn describe(&self) -> String {
        let i = &self.adapter_info;
        // Browsers may hide the adapter's name and driver.
        let name = if i.name.is_empty() {
            "unnamed adapter"
        } else {
            &i.name
        };
        let driver = if i.driver_info.is_empty() {
            String::new()
        } else {
            format!(", driver {}", i.driver_info)
        };
        format!("{name} ({:?}, {:?}{driver})", i.backend, i.device_type)
    }

    /// Runs `f` inside validation and out-of-memory error scopes and turns a caught error into `GpuError`;
    /// on a device that has failed already, fails without running it.
    pub async fn scoped<T>(&self, f: impl FnOnce() -> T) -> Result<T, GpuError> {
        self.check()?;
        let oom = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let validation = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let out = f();
        let v = validation.pop().await;
        let o = oom.pop().await;
        if v.is_some() {
            // A command refused because the device is lost: let the loss be reported, and kept.
            let _ = self.drive();
        }
        self.check()?;
        match (v, o) {
            (_, Some(e)) => Err(GpuError::OutOfMemory(one_line(&e.to_string()))),
            (Some(e), None) => Err(GpuError::Command(one_line(&e.to_string()))),
            (None, None) => Ok(out),
        }
    }
}
