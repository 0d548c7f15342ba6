//! The machine's matrix-product rate in this sitting: burn's matmul on flex at 2048 × 2048 ×
//! 2048 (2·2048³ = 17.2 GFLOP per call), the roofline's peak in `tools/bench.sh` (each path's
//! GFLOP/s is given as a share of it). The same rule of clean calls as the paths it is set
//! beside.

use burn::tensor::{Device, Distribution, Tensor};
use criterion::{Criterion, criterion_group, criterion_main};

mod common;

const N: usize = 2048;

fn bench(cr: &mut Criterion) {
    let device = Device::flex();
    let a = Tensor::<2>::random([N, N], Distribution::Normal(0.0, 1.0), &device);
    let b = Tensor::<2>::random([N, N], Distribution::Normal(0.0, 1.0), &device);
    let mut g = cr.benchmark_group("gemm_probe");
    g.sample_size(10);
    let id = "gemm_probe/matmul_2048";
    common::record_flops(id, 2.0 * (N as f64).powi(3));
    g.bench_function("matmul_2048", |bch| {
        common::iter(bch, id, || a.clone().matmul(b.clone()).into_data())
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
