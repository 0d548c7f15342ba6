//! Nearest-code search: N latents of width 256 against K = 64 and 256 codes, on flex (CPU).
//!
//! Three ways: a straightforward per-vector loop on the host, the distance matrix with
//! explicit broadcasting (‖z − c‖² over a (N, K, D) tensor), and the matmul form
//! ‖z‖² − 2 z Cᵀ + ‖C‖² that `Quantizer::nearest` uses. A table of latents/s and achieved
//! GFLOP/s (2·N·K·D for the matmul form) is printed first; criterion then measures each.

use std::hint::black_box;
use std::time::Instant;

use burn::tensor::{Device, Distribution, Tensor};
use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use vqvae2::Quantizer;

mod common;

const D: usize = 256;

fn host<const R: usize>(t: Tensor<R>) -> Vec<f32> {
    t.into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .unwrap()
}

fn loop_nearest(z: &[f32], c: &[f32], k: usize) -> Vec<usize> {
    z.chunks_exact(D)
        .map(|zv| {
            let mut best = (f32::INFINITY, 0);
            for j in 0..k {
                let cv = &c[j * D..(j + 1) * D];
                let d: f32 = zv.iter().zip(cv).map(|(a, b)| (a - b) * (a - b)).sum();
                if d < best.0 {
                    best = (d, j);
                }
            }
            best.1
        })
        .collect()
}

fn broadcast_nearest(z: &Tensor<2>, c: &Tensor<2>) -> Tensor<2, burn::tensor::Int> {
    let [n, _] = z.dims();
    let [k, _] = c.dims();
    let diff = z.clone().reshape([n, 1, D]) - c.clone().reshape([1, k, D]);
    diff.square().sum_dim(2).reshape([n, k]).argmin(1)
}

fn time<F: FnMut()>(mut f: F) -> f64 {
    f();
    let reps = 5;
    let t = Instant::now();
    for _ in 0..reps {
        f();
    }
    t.elapsed().as_secs_f64() / reps as f64
}

fn table(device: &Device) {
    println!("\nnearest-code search, D = {D}, flex CPU backend");
    println!(
        "{:>6} {:>4} {:>14} {:>12} {:>14} {:>12} {:>12}",
        "N", "K", "FLOP (2NKD)", "loop lat/s", "broadcast lat/s", "matmul lat/s", "matmul GFLOP/s"
    );
    for k in [64usize, 256] {
        let q = Quantizer::new(k, D, device);
        let c = q.codebook.val();
        let ch = host(c.clone());
        for n in [256usize, 1024, 4096, 16384] {
            let z = Tensor::<2>::random([n, D], Distribution::Normal(0.0, 0.1), device);
            let zh = host(z.clone());
            let flop = 2.0 * n as f64 * k as f64 * D as f64;
            let t_loop = time(|| {
                black_box(loop_nearest(&zh, &ch, k));
            });
            let t_b = if n <= 4096 {
                time(|| {
                    black_box(host(broadcast_nearest(&z, &c).float()));
                })
            } else {
                f64::NAN
            };
            let t_m = time(|| {
                black_box(host(q.nearest(z.clone()).float()));
            });
            println!(
                "{n:>6} {k:>4} {flop:>14.3e} {:>12.3e} {:>14.3e} {:>12.3e} {:>12.1}",
                n as f64 / t_loop,
                n as f64 / t_b,
                n as f64 / t_m,
                flop / t_m / 1e9
            );
        }
    }
    println!();
}

fn bench(cr: &mut Criterion) {
    let device = Device::flex();
    table(&device);
    let mut g = cr.benchmark_group("codebook_lookup");
    g.sample_size(10);
    for k in [64usize, 256] {
        let q = Quantizer::new(k, D, &device);
        let ch = host(q.codebook.val());
        for n in [256usize, 4096, 16384] {
            let z = Tensor::<2>::random([n, D], Distribution::Normal(0.0, 0.1), &device);
            let zh = host(z.clone());
            g.throughput(Throughput::Elements(n as u64));
            g.bench_with_input(BenchmarkId::new(format!("matmul_k{k}"), n), &n, |b, _| {
                let id = format!("codebook_lookup/matmul_k{k}/{n}");
                common::record_flops(&id, vqvae2::flops::codebook_lookup(n, k, D));
                common::iter(b, &id, || host(q.nearest(z.clone()).float()))
            });
            if n == 16384 {
                // Each host search this CPU runs, alone (matmul_ uses the first).
                for (name, search) in vqvae2::nearest::searches() {
                    let id = BenchmarkId::new(format!("{name}_k{k}"), n);
                    g.bench_with_input(id, &n, |b, _| b.iter(|| search(&zh, &ch, D)));
                }
            }
            g.bench_with_input(BenchmarkId::new(format!("loop_k{k}"), n), &n, |b, _| {
                b.iter(|| loop_nearest(&zh, &ch, k))
            });
        }
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
