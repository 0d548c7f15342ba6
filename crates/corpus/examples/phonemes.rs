//! Prints the phonemes eSpeak reports for a sentence, with their start times and visemes.
//! `cargo run --release -p corpus --example phonemes -- "The birch canoe slid."`

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let text = std::env::args()
        .nth(1)
        .unwrap_or_else(|| corpus::synth::SENTENCES[0].into());
    let es = corpus::synth::espeak::Espeak::new()?;
    let voice = corpus::synth::voice(0, corpus::Gender::Male, corpus::Emotion::Neutral, 1);
    let utt = es.speak(&text, &voice)?;
    println!("{} samples at {} Hz", utt.samples.len(), utt.sample_rate);
    for p in &utt.phonemes {
        println!(
            "{:>6} ms  {:<6} {:?}",
            p.start_ms,
            p.name,
            corpus::synth::face::viseme(&p.name)
        );
    }
    Ok(())
}
