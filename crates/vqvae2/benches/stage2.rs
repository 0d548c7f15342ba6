//! Stage-2 generation at the paper's size on flex (CPU): 10 s of speech features (250 face
//! frames, HuBERT width 768) → sampled codes → frozen decoder → `(250, 103)`, in one window and
//! in 64-frame windows with overlap. The bar to beat, PyTorch on the same 2-core CPU: 80 ms.

use burn::module::Module;
use burn::tensor::{Device, Distribution, Tensor};
use criterion::{Criterion, criterion_group, criterion_main};
use vqvae2::{Generator, Request, Stage1Config, Stage2Config};

mod common;

fn host(t: Tensor<2>) -> Vec<f32> {
    t.into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .unwrap()
}

fn bench(cr: &mut Criterion) {
    let device = Device::flex();
    let c1 = Stage1Config::paper();
    let c2 = Stage2Config::default();
    let stage1 = c1.init(&device).valid();
    let stage2 = c2.init(&c1, &device).valid();
    let frames = 250;
    let speech = host(Tensor::random(
        [frames, c2.speech_dim],
        Distribution::Normal(0.0, 1.0),
        &device,
    ));
    let mut ids = vec![0.0f32; c1.n_ids];
    ids[0] = 1.0;
    let text = host(Tensor::random(
        [1, c1.text_dim],
        Distribution::Normal(0.0, 0.3),
        &device,
    ));
    // One window of 250 frames; the 64-frame windows are not counted.
    common::record_flops(
        "stage2_paper/generate_10s_one_window",
        vqvae2::flops::generation(&c1, &c2, frames),
    );
    let mut g = cr.benchmark_group("stage2_paper");
    g.sample_size(10);
    for (name, window, overlap) in [
        ("generate_10s_one_window", 256, 0),
        ("generate_10s_windows_64", 64, 16),
    ] {
        let generator = Generator::new(stage1.clone(), stage2.clone(), &c1, &c2)
            .with_window(window, overlap)
            .unwrap();
        g.bench_function(name, |b| {
            common::iter(b, &format!("stage2_paper/{name}"), || {
                generator
                    .generate(
                        &Request {
                            speech: &speech,
                            frames,
                            identity: &ids,
                            text: vqvae2::TextInput::Clip(&text),
                        },
                        1,
                        0,
                        &device,
                    )
                    .unwrap()
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
