//! GPU faults (issue 15): a device lost on the way does not end the run. Lavapipe lets a test destroy its
//! device, which is what a driver reset or a browser reclaiming the GPU looks like to wgpu.

mod common;

use refpose::solve::config::Sampler;
use refpose::solve::estimate::{estimate, Backend};
use refpose::solve::SearchConfig;

#[test]
fn a_lost_gpu_device_gives_the_cpu_twins_estimate_and_says_so() {
    let ctx = common::gpu();
    let pair = common::sample_pair();
    let mut cfg = SearchConfig::fast();
    cfg.sampler = Sampler::Uniform { count: 64 };
    cfg.refine.as_mut().expect("refines").evaluations = 4;
    let on_cpu = pollster::block_on(estimate(Backend::Cpu, &pair.pair, &cfg)).expect("CPU twins");
    ctx.device.destroy();
    let est = pollster::block_on(estimate(Backend::Gpu(&ctx), &pair.pair, &cfg))
        .expect("the run carries on");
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
