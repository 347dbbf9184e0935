//! GPU faults (issue 15): a device lost on the way, out of memory, short of limits or refusing a shader does
//! not end the run. Lavapipe lets a test destroy its device (what a driver reset or a browser reclaiming
//! the GPU looks like to wgpu), open it with smaller limits, and compile a broken shader on it; it cannot
//! run out of memory, so a test limits the memory the context hands out.

mod common;

use refpose::gpu::{GpuContext, GpuError};
use refpose::solve::config::Sampler;
use refpose::solve::estimate::{estimate, Backend, Estimate};
use refpose::solve::SearchConfig;

#[test]
fn a_lost_gpu_device_gives_the_cpu_twins_estimate_and_says_so() {
    let ctx = common::gpu();
    let on_cpu = small_estimate(Backend::Cpu);
    ctx.device.destroy();
    let est = small_estimate(Backend::Gpu(&ctx));
    let why = est.fallback.clone().expect("the fallback is said");
    assert!(
        why.contains("the CPU twins made the estimate instead"),
        "{why}"
    );
    assert!(!why.contains('\n'), "one line: {why}");
    assert_eq!(est.device(Backend::Gpu(&ctx)), "cpu");
    assert_eq!(est.loss(), on_cpu.loss());
    assert_eq!(est.pose(), on_cpu.pose());
    assert!(ctx.check().is_err(), "the context remembers its fault");
}

/// The small search of these tests on `backend`.
fn small_estimate(backend: Backend<'_>) -> Estimate {
    let pair = common::sample_pair();
    let mut cfg = SearchConfig::fast();
    cfg.sampler = Sampler::Uniform { count: 64 };
    cfg.refine.as_mut().expect("refines").evaluations = 4;
    pollster::block_on(estimate(backend, &pair.pair, &cfg)).expect("the run carries on")
}

/// The same candidate wins in batches of another size, scored to within rounding (a render's position in
/// its atlas moves its pixels by rounding errors), and the refinement, one render at a time, is the same.
fn same_search_and_refinement(est: &Estimate, whole: &Estimate) {
    assert_eq!(est.search.best.pose(), whole.search.best.pose());
    let (a, b) = (est.search.best.loss, whole.search.best.loss);
    assert!((a - b).abs() <= 1e-6 * b, "search losses {a} and {b}");
    assert_eq!(est.loss(), whole.loss());
    assert_eq!(est.pose(), whole.pose());
}

#[test]
fn out_of_gpu_memory_the_batches_shrink_and_the_result_stays_the_same() {
    let ctx = common::gpu();
    let whole = small_estimate(Backend::Gpu(&ctx));
    assert_eq!(whole.shrunk, None);
    // Lavapipe cannot run out of memory: this device refuses render targets above 16 MiB as a full one
    // would (the full-size loss's are 5.9 MiB a render, the coarse level's a quarter).
    let small = common::gpu().limit_memory(16 << 20);
    let est = small_estimate(Backend::Gpu(&small));
    let why = est.device_note().expect("the shrinking is said");
    assert!(
        why.contains("the GPU ran out of memory for") && why.contains("at a time"),
        "{why}"
    );
    assert_eq!(est.fallback, None, "the GPU carried on: {why}");
    assert!(est.device(Backend::Gpu(&small)).starts_with("gpu: "));
    same_search_and_refinement(&est, &whole);
    assert!(
        small.check().is_ok(),
        "running out of memory is not a fault"
    );
    // The device keeps the batch size that fitted: the next estimate on it runs out of nothing.
    let again = small_estimate(Backend::Gpu(&small));
    assert_eq!(again.device_note(), None);
    same_search_and_refinement(&again, &whole);
}

#[test]
fn a_gpu_without_memory_for_one_render_hands_over_to_the_cpu_twins() {
    let on_cpu = small_estimate(Backend::Cpu);
    let none = common::gpu().limit_memory(1 << 10);
    let est = small_estimate(Backend::Gpu(&none));
    let why = est.device_note().expect("said");
    assert!(
        why.contains("ran out of memory")
            && why.contains("the CPU twins made the estimate instead"),
        "{why}"
    );
    assert_eq!(est.device(Backend::Gpu(&none)), "cpu");
    assert_eq!(est.pose(), on_cpu.pose());
}

#[test]
fn a_smaller_device_gives_smaller_batches_and_the_same_result() {
    let ctx = common::gpu();
    let whole = small_estimate(Backend::Gpu(&ctx));
    let limits = wgpu::Limits {
        // Four 480x360 renders to an atlas, one to an MS-SSIM chunk.
        max_texture_dimension_2d: 1024,
        max_storage_buffer_binding_size: 8 << 20,
        ..wgpu::Limits::default()
    };
    let small = pollster::block_on(GpuContext::with_limits(limits)).expect("a smaller device");
    assert_eq!(small.limits.max_texture_dimension_2d, 1024);
    let est = small_estimate(Backend::Gpu(&small));
    assert_eq!(est.device_note(), None);
    same_search_and_refinement(&est, &whole);
}

#[test]
fn a_device_short_of_what_the_kernels_need_is_refused_naming_each_limit() {
    std::env::set_var("XDG_RUNTIME_DIR", std::env::temp_dir());
    let limits = wgpu::Limits {
        max_compute_invocations_per_workgroup: 128,
        max_storage_buffers_per_shader_stage: 4,
        ..wgpu::Limits::default()
    };
    let err = pollster::block_on(GpuContext::with_limits(limits)).expect_err("refused");
    let why = err.to_string();
    assert!(matches!(err, GpuError::Limits(_)), "{why}");
    assert!(
        why.contains(
            "max_compute_invocations_per_workgroup is 128 (the kernels need at least 256)"
        ) && why
            .contains("max_storage_buffers_per_shader_stage is 4 (the kernels need at least 7)"),
        "{why}"
    );
}

#[test]
fn a_shader_that_does_not_compile_is_reported_with_its_message_and_the_cpu_twins_carry_on() {
    let ctx = common::gpu();
    let on_cpu = small_estimate(Backend::Cpu);
    // What a driver or browser that rejects one of the kernels looks like to wgpu.
    let _ = ctx
        .device
        .create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("a kernel"),
            source: wgpu::ShaderSource::Wgsl("fn main( {".into()),
        });
    let why = ctx.check().expect_err("the failure is kept").to_string();
    assert!(
        why.contains("a kernel") && why.contains("expected"),
        "{why}"
    );
    let est = small_estimate(Backend::Gpu(&ctx));
    let note = est.device_note().expect("said");
    assert!(
        note.contains("a kernel") && note.contains("the CPU twins made the estimate instead"),
        "{note}"
    );
    assert_eq!(est.pose(), on_cpu.pose());
}
