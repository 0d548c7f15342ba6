//! Real-time factor of each speech encoder on 10 s of audio (flex, CPU): the log-mel front end,
//! the logmel encoder, Whisper tiny (the real tiny.en when `tools/setup.sh` has fetched it) and
//! HuBERT-Base / wav2vec 2.0-Base at full size (random weights: the cost does not depend on
//! them). RTF = seconds of compute per second of audio; criterion reports the time for 10 s.

use burn::module::Module;
use burn::tensor::{Device, Tensor, TensorData};
use criterion::{Criterion, criterion_group, criterion_main};
use speech::wav2vec2::Wav2Vec2Config;
use speech::{LogMelEncoder, SpeechEncoder};

fn audio(seconds: f64) -> Vec<f32> {
    (0..(seconds * 16000.0) as usize)
        .map(|i| {
            let t = i as f32 / 16000.0;
            0.3 * (2.0 * std::f32::consts::PI * 180.0 * t).sin()
                * (2.0 * std::f32::consts::PI * 3.0 * t).sin()
        })
        .collect()
}

fn base_config() -> Wav2Vec2Config {
    serde_json::from_str(
        r#"{"model_type": "hubert", "conv_dim": [512,512,512,512,512,512,512],
            "conv_kernel": [10,3,3,3,3,2,2], "conv_stride": [5,2,2,2,2,2,2],
            "hidden_size": 768, "num_hidden_layers": 12, "num_attention_heads": 12,
            "intermediate_size": 3072}"#,
    )
    .unwrap()
}

fn bench(c: &mut Criterion) {
    let a = audio(10.0);
    let device = Device::flex();
    let mut g = c.benchmark_group("speech_10s");
    g.sample_size(10);
    g.bench_function("logmel_front_end", |b| {
        b.iter(|| speech::logmel::log_mel(&a))
    });
    g.bench_function("logmel_encoder", |b| {
        b.iter(|| LogMelEncoder.encode(&a).unwrap())
    });
    let dir = std::env::var_os("VQFACE_WHISPER_DIR")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| {
            std::path::PathBuf::from(std::env::var_os("HOME").unwrap_or_default())
                .join(".cache/vqface/whisper-tiny.en")
        });
    if let Ok(w) = speech::whisper::load(&dir, &device) {
        g.bench_function("whisper_tiny_en", |b| b.iter(|| w.encode(&a).unwrap()));
    } else {
        eprintln!(
            "{}: no Whisper tiny.en; run tools/setup.sh to benchmark it",
            dir.display()
        );
    }
    let model = base_config().init(&device).valid();
    let x = Tensor::<2>::from_data(TensorData::new(a.clone(), [1, a.len()]), &device);
    g.bench_function("hubert_base_size", |b| {
        b.iter(|| model.forward(x.clone()).into_data())
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
