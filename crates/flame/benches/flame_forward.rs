//! FLAME forward pass: 256 frames of the full-size synthetic head (4843 vertices, 300 shape +
//! 100 expression components), on the flex CPU backend.

use burn::tensor::{Device, Tensor, TensorData};
use criterion::{Criterion, criterion_group, criterion_main};
use flame::{FRAME_DIM, FlameLayer, to_vec};

fn bench(c: &mut Criterion) {
    let model = flame::synthetic::generate(0).model;
    let device = Device::flex();
    let layer = FlameLayer::new(&model, &device);
    let t = 256;
    let params: Vec<f32> = (0..t * FRAME_DIM)
        .map(|i| ((i * 37 % 101) as f32 / 101.0 - 0.5) * 0.2)
        .collect();
    let params = Tensor::<2>::from_data(TensorData::new(params, [t, FRAME_DIM]), &device);
    let shape = Tensor::<1>::zeros([300], &device);
    let mut g = c.benchmark_group("flame");
    g.sample_size(20);
    g.bench_function("decode_sequence_256_frames", |b| {
        b.iter(|| {
            to_vec(
                layer
                    .decode_sequence(params.clone(), shape.clone())
                    .unwrap(),
            )
        })
    });
    let host: Vec<f32> = to_vec(params.clone());
    g.bench_function("decode_sequence_host_256_frames", |b| {
        b.iter(|| layer.decode_sequence_host(&host, &[]).unwrap())
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
