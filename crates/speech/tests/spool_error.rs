//! A temporary file that cannot be made is an error naming the audio being decoded, not a
//! bare I/O message. Its own test binary: it points TMPDIR at a missing folder for the whole
//! process.

use std::path::Path;

#[test]
fn a_spool_that_cannot_be_made_names_the_audio() {
    let wav = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/tone_s16.wav");
    assert!(wav.exists(), "{wav:?}");
    // SAFETY: the only test of this binary; nothing else reads the environment meanwhile.
    unsafe { std::env::set_var("TMPDIR", "/nonexistent/vqface-spool") };
    let e = speech::load_16k_spooled(&wav).unwrap_err().to_string();
    assert!(e.contains("tone_s16.wav"), "{e}");
    assert!(e.contains("temporary file"), "{e}");
}
