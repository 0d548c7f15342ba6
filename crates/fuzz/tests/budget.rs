//! The CI budget of the fuzzer: about a minute over every parser; nothing may panic or hang.
//! `VQFACE_FUZZ_SECONDS` changes the budget (the long run: `cargo run --release -p fuzz --
//! --seconds 1800`).

#[test]
fn every_parser_survives_its_mutations() {
    let seconds: u64 = std::env::var("VQFACE_FUZZ_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(60);
    let out = tempfile::tempdir().unwrap();
    let reports = fuzz::run_all(std::time::Duration::from_secs(seconds), 0, out.path()).unwrap();
    let mut failures = Vec::new();
    for r in &reports {
        eprintln!(
            "{:<16} {:>8} inputs, {:>6} accepted",
            r.name, r.inputs, r.accepted
        );
        assert!(r.inputs > 1, "{} ran no mutated input", r.name);
        assert!(
            r.accepted >= 1,
            "{}: its unmutated seeds must parse",
            r.name
        );
        if !r.panics.is_empty() || r.hang.is_some() {
            failures.push(format!("{}: {:?} {:?}", r.name, r.panics, r.hang));
        }
    }
    assert!(failures.is_empty(), "findings: {failures:#?}");
}
