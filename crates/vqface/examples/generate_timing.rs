//! `Model.generate` of the Python package, timed from Rust: the same library calls on a run
//! loaded once (decode the file, parse the sentences, check, generate), for
//! `tools/python_bench.py`, which alternates batches of calls here with the same calls from
//! Python so that both see the same state of a shared machine.
//!
//! `generate_timing RUN AUDIO TEXT SAMPLES`; protocol on stdin/stdout, one line each:
//! `generate N` → a JSON array of the N calls' wall times in seconds; `quit` (or the end of
//! stdin) ends it.

use std::io::{BufRead, Write};
use std::path::PathBuf;
use std::time::Instant;

use vqface::service::{KeyedText, Request, Service, Source, Windowing};

/// One call, as `Model.generate(AUDIO, [TEXT], samples=SAMPLES)` makes it.
fn call(service: &Service, audio: &std::path::Path, text: &[String], samples: usize) -> usize {
    let texts = KeyedText::parse_all(text).expect("text");
    let speech = speech::load_16k(audio).expect("audio").samples;
    let name = audio.display().to_string();
    let checked = service
        .check(Request {
            audio: speech::Samples::Memory(&speech),
            audio_name: &name,
            texts: &texts,
            subject: None,
            samples,
            seed: 0,
            cached: true,
            strict_subject: false,
        })
        .expect("request");
    let g = service
        .generate(&checked, &Source::Vqface)
        .expect("generate");
    std::hint::black_box(g.samples.concat()).len()
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [run, audio, text, samples] = args.as_slice() else {
        eprintln!("usage: generate_timing RUN AUDIO TEXT SAMPLES");
        std::process::exit(2);
    };
    let service = Service::load(&PathBuf::from(run), Windowing::default()).expect("run");
    let (audio, text) = (PathBuf::from(audio), vec![text.clone()]);
    let samples: usize = samples.parse().expect("SAMPLES");
    let stdin = std::io::stdin();
    let mut out = std::io::stdout().lock();
    for line in stdin.lock().lines() {
        let line = line.expect("stdin");
        let Some(n) = line.strip_prefix("generate ") else {
            break;
        };
        let n: usize = n.trim().parse().expect("N");
        let times: Vec<f64> = (0..n)
            .map(|_| {
                let t = Instant::now();
                call(&service, &audio, &text, samples);
                t.elapsed().as_secs_f64()
            })
            .collect();
        writeln!(out, "{}", serde_json::to_string(&times).expect("json")).expect("stdout");
        out.flush().expect("stdout");
    }
}
