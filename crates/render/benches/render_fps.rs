//! Frames per second rendering 512×512 frames (4× supersampled) of the full-size synthetic head.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use render::{Camera, MeshRenderer};

fn bench(c: &mut Criterion) {
    let m = flame::synthetic::generate(0).model;
    let r = MeshRenderer::new(&m.faces, m.n_verts).unwrap();
    let cam = Camera::default().centred_on(&m.v_template);
    let mut g = c.benchmark_group("render");
    g.sample_size(20);
    g.throughput(Throughput::Elements(1));
    g.bench_function("frame_512x512_one_thread", |b| {
        b.iter(|| r.render(&m.v_template, None, &cam).unwrap())
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
