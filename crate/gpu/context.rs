//! The one place that talks to the adapter: instance, adapter, device, error scope.
//!
//! Everything runs against `wgpu::Limits::default()` so the same code fits lavapipe natively and the
//! browser's WebGPU (SwiftShader included).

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
    /// The adapter refused a device with the default limits.
    #[error("the GPU adapter refused a device with WebGPU's default limits: {0}")]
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
    /// The device was lost, or reported an error outside a checked command: nothing it does after
    /// that can be trusted.
    #[error("{0}")]
    Fault(String),
}

/// The first loss or unchecked error a device reported.
type Fault = Arc<Mutex<Option<String>>>;

/// Keeps `what` (on one line: wgpu's messages span several) unless a fault is kept already.
fn record(fault: &Fault, what: String) {
    if let Ok(mut f) = fault.lock() {
        f.get_or_insert_with(|| what.split_whitespace().collect::<Vec<_>>().join(" "));
    }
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
    /// The limits the device was created with: `wgpu::Limits::default()`.
    pub limits: wgpu::Limits,
    /// Set when the device is lost or reports an error no error scope caught (wgpu's default handler
    /// would panic).
    fault: Fault,
}

impl GpuContext {
    /// Finds an adapter (Vulkan natively, WebGPU on wasm32) and opens a device with default limits.
    pub async fn new() -> Result<Self, GpuError> {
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
        let limits = wgpu::Limits::default();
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
        })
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
        match v.or(o) {
            Some(e) => Err(GpuError::Command(e.to_string())),
            None => self.check().map(|()| out),
        }
    }
}
