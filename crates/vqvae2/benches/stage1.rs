//! Stage 1 at the paper's size on flex (CPU): forward (B = 1, T = 256) and one training step
//! (B = 16, T = 256: forward, backward, Adam), and the `quick` preset's training step (the
//! main job's), also through burn's decomposed attention. `tools/bench.sh` puts them beside
//! PyTorch's.

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, Distribution, Tensor};
use criterion::{Criterion, criterion_group, criterion_main};
use vqvae2::Stage1Config;
use vqvae2::stage1::Batch;

mod common;

fn batch(c: &Stage1Config, b: usize, t: usize, device: &Device) -> Batch {
    Batch {
        face: Tensor::random([b, t, 103], Distribution::Normal(0.0, 0.5), device),
        lengths: vec![t; b],
        identity: Tensor::random([b, c.n_ids], Distribution::Uniform(0.0, 1.0), device),
        text: Tensor::random([b, c.text_dim], Distribution::Normal(0.0, 0.3), device),
    }
}

fn bench(cr: &mut Criterion) {
    let c = Stage1Config::paper();
    let mut g = cr.benchmark_group("stage1_paper");
    g.sample_size(10);
    let device = Device::flex();
    let m = c.init(&device);
    let b1 = batch(&c, 1, 256, &device);
    common::record_flops(
        "stage1_paper/forward_b1_t256",
        vqvae2::flops::stage1_forward(&c, 1, 256),
    );
    g.bench_function("forward_b1_t256", |b| {
        common::iter(b, "stage1_paper/forward_b1_t256", || {
            m.forward(&b1).recon.into_data()
        })
    });
    let ad = device.clone().autodiff();
    g.measurement_time(std::time::Duration::from_secs(60));
    train_step(&mut g, "stage1_paper", &c, &ad);
    g.finish();

    // The main job's step: the `quick` preset, its batch (16) and crop (256 frames).
    let mut g = cr.benchmark_group("stage1_quick");
    g.sample_size(10);
    train_step(&mut g, "stage1_quick", &Stage1Config::quick(), &ad);
    g.finish();

    // The same step through burn's decomposed attention (`fused_attention: false`), for the
    // fused kernel's gain in the same sitting.
    let mut g = cr.benchmark_group("stage1_quick_burn_attention");
    g.sample_size(10);
    let c = Stage1Config {
        fused_attention: false,
        ..Stage1Config::quick()
    };
    train_step(&mut g, "stage1_quick_burn_attention", &c, &ad);
    g.finish();
}

/// One training step (forward, backward, Adam) at B = 16, T = 256.
fn train_step(
    g: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>,
    group: &str,
    c: &Stage1Config,
    ad: &Device,
) {
    let mut model = c.init(ad);
    let mut optim = AdamConfig::new().init();
    let b16 = batch(c, 16, 256, ad);
    let id = format!("{group}/train_step_b16_t256");
    common::record_flops(&id, vqvae2::flops::stage1_train_step(c, 16, 256));
    g.bench_function("train_step_b16_t256", |b| {
        common::iter(b, &id, || {
            let out = model.forward(&b16);
            let grads = GradientsParams::from_grads(out.loss.total.backward(), &model);
            model = optim.step(1e-4, model.clone(), grads);
        })
    });
    let _ = model.valid();
}

criterion_group!(benches, bench);
criterion_main!(benches);
