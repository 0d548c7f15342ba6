//! The two inference paths of `benches/` (stage-1 forward at B = 1, T = 256; stage-2
//! generation of 10 s in one window), timed on request, for `tools/bench_interleaved.py`:
//! it alternates batches of calls here with the same calls in PyTorch, so that both see the
//! same state of a shared machine (criterion and the PyTorch script run minutes apart, and
//! on this kind of host the two inference ratios moved by a third between sittings).
//!
//! Protocol on stdin/stdout, one line each: `forward N` or `generate N` → a JSON array of the
//! N calls' wall times in seconds; `quit` (or the end of stdin) ends it. The models are
//! drawn from fixed seeds and built once, as in the benches.

use std::io::{BufRead, Write};
use std::time::Instant;

use burn::module::Module;
use burn::tensor::{Device, Distribution, Tensor};
use vqvae2::stage1::Batch;
use vqvae2::{Generator, Request, Stage1Config, Stage2Config};

fn main() {
    let device = Device::flex();
    device.seed(0);
    let c1 = Stage1Config::paper();
    let c2 = Stage2Config::default();
    let stage1 = c1.init(&device).valid();
    let stage2 = c2.init(&c1, &device).valid();
    // Stage 1 at B = 1, T = 256, as `benches/stage1.rs`.
    let b1 = Batch {
        face: Tensor::random([1, 256, 103], Distribution::Normal(0.0, 0.5), &device),
        lengths: vec![256],
        identity: Tensor::random([1, c1.n_ids], Distribution::Uniform(0.0, 1.0), &device),
        text: Tensor::random([1, c1.text_dim], Distribution::Normal(0.0, 0.3), &device),
    };
    // Stage 2, 10 s in one window, as `benches/stage2.rs`.
    let frames = 250;
    let speech = vqvae2::host(Tensor::<2>::random(
        [frames, c2.speech_dim],
        Distribution::Normal(0.0, 1.0),
        &device,
    ));
    let mut ids = vec![0.0f32; c1.n_ids];
    ids[0] = 1.0;
    let text = vqvae2::host(Tensor::<2>::random(
        [1, c1.text_dim],
        Distribution::Normal(0.0, 0.3),
        &device,
    ));
    let generator = match Generator::new(stage1.clone(), stage2, &c1, &c2).with_window(256, 0) {
        Ok(g) => g,
        Err(e) => {
            eprintln!("infer_timing: {e}");
            std::process::exit(1);
        }
    };
    let request = Request {
        speech: &speech,
        frames,
        identity: &ids,
        text: vqvae2::TextInput::Clip(&text),
    };
    let stdin = std::io::stdin();
    let mut out = std::io::stdout();
    for line in stdin.lock().lines() {
        let Ok(line) = line else { break };
        let mut words = line.split_whitespace();
        let (what, n) = (
            words.next(),
            words.next().and_then(|n| n.parse::<usize>().ok()),
        );
        let times: Vec<f64> = match (what, n) {
            (Some("forward"), Some(n)) => timed(n, || {
                let _ = stage1.forward(&b1).recon.into_data();
            }),
            (Some("generate"), Some(n)) => timed(n, || {
                if let Err(e) = generator.generate(&request, 1, 0, &device) {
                    eprintln!("infer_timing: {e}");
                    std::process::exit(1);
                }
            }),
            (Some("quit"), _) => break,
            _ => {
                eprintln!(
                    "infer_timing: expected `forward N`, `generate N` or `quit`, got {line:?}"
                );
                std::process::exit(2);
            }
        };
        let line = serde_json::to_string(&times).unwrap_or_default();
        if writeln!(out, "{line}").and_then(|_| out.flush()).is_err() {
            break;
        }
    }
}

/// The wall times of `n` calls of `f`, in seconds.
fn timed(n: usize, mut f: impl FnMut()) -> Vec<f64> {
    (0..n)
        .map(|_| {
            let t0 = Instant::now();
            f();
            t0.elapsed().as_secs_f64()
        })
        .collect()
}
