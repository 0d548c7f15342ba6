//! libespeak-ng in synchronous mode with phoneme events: speech plus the start time of every
//! phoneme, which the `espeak-ng` command does not report.
//!
//! The library is opened at run time (Debian package `libespeak-ng1`, installed by
//! `tools/setup.sh`), so the workspace builds without it; only `corpus synth` needs it.

use std::ffi::{CStr, CString, c_char, c_int, c_short, c_uint, c_void};
use std::sync::Mutex;

use libloading::{Library, Symbol};

#[derive(Debug, thiserror::Error)]
pub enum EspeakError {
    #[error(
        "cannot load libespeak-ng ({0}); install it with `apt-get install -y espeak-ng libespeak-ng1` (tools/setup.sh does)"
    )]
    Library(String),
    #[error("espeak-ng: {0}")]
    Call(String),
}

#[repr(C)]
#[derive(Clone, Copy)]
union EventId {
    number: c_int,
    name: *const c_char,
    string: [c_char; 8],
}

#[repr(C)]
struct Event {
    kind: c_int,
    unique_identifier: c_uint,
    text_position: c_int,
    length: c_int,
    audio_position: c_int,
    sample: c_int,
    user_data: *mut c_void,
    id: EventId,
}

const EVENT_LIST_TERMINATED: c_int = 0;
const EVENT_PHONEME: c_int = 7;
const AUDIO_OUTPUT_SYNCHRONOUS: c_int = 2;
const INITIALIZE_PHONEME_EVENTS: c_int = 0x0001;
const INITIALIZE_DONT_EXIT: c_int = 0x8000;
const POS_CHARACTER: c_int = 1;
const CHARS_UTF8: c_uint = 1;
const PARAM_RATE: c_int = 1;
const PARAM_VOLUME: c_int = 2;
const PARAM_PITCH: c_int = 3;
const PARAM_RANGE: c_int = 4;

type Callback = unsafe extern "C" fn(*mut c_short, c_int, *mut Event) -> c_int;

/// A phoneme (eSpeak mnemonic) and when it starts, in ms from the start of the audio.
#[derive(Clone, Debug, PartialEq)]
pub struct Phoneme {
    pub name: String,
    pub start_ms: u32,
}

/// What one utterance produced.
#[derive(Clone, Debug)]
pub struct Utterance {
    pub samples: Vec<i16>,
    pub sample_rate: u32,
    pub phonemes: Vec<Phoneme>,
}

/// Voice and prosody for one utterance.
#[derive(Clone, Debug, PartialEq)]
pub struct Voice {
    /// `en+m3`, `en+f2`, …
    pub name: String,
    /// Words per minute (80–450).
    pub rate: i32,
    /// Base pitch 0–100 (50 normal).
    pub pitch: i32,
    /// Pitch range 0–100 (50 normal).
    pub range: i32,
    /// Amplitude 0–200 (100 normal).
    pub volume: i32,
}

#[derive(Default)]
struct Capture {
    samples: Vec<i16>,
    phonemes: Vec<Phoneme>,
}

static CAPTURE: Mutex<Option<Capture>> = Mutex::new(None);

unsafe extern "C" fn on_synth(wav: *mut c_short, n: c_int, events: *mut Event) -> c_int {
    let mut guard = match CAPTURE.lock() {
        Ok(g) => g,
        Err(p) => p.into_inner(),
    };
    let Some(cap) = guard.as_mut() else { return 0 };
    if !wav.is_null() && n > 0 {
        // SAFETY: espeak passes `n` valid samples at `wav` for the duration of the call.
        cap.samples
            .extend_from_slice(unsafe { std::slice::from_raw_parts(wav, n as usize) });
    }
    let mut e = events;
    // SAFETY: the event list is terminated by an EVENT_LIST_TERMINATED entry.
    unsafe {
        while !e.is_null() && (*e).kind != EVENT_LIST_TERMINATED {
            if (*e).kind == EVENT_PHONEME {
                let raw = (*e).id.string;
                let bytes: Vec<u8> = raw
                    .iter()
                    .take_while(|&&c| c != 0)
                    .map(|&c| c as u8)
                    .collect();
                cap.phonemes.push(Phoneme {
                    name: String::from_utf8_lossy(&bytes).into_owned(),
                    start_ms: (*e).audio_position.max(0) as u32,
                });
            }
            e = e.add(1);
        }
    }
    0
}

/// The loaded library. eSpeak keeps global state, so one synthesis runs at a time.
pub struct Espeak {
    lib: Library,
    sample_rate: u32,
}

static LOCK: Mutex<()> = Mutex::new(());

unsafe extern "C" {
    /// The C library's generator, which eSpeak's breathy voice variants draw noise from.
    fn srand(seed: c_uint);
}

/// FNV-1a of the utterance's text and voice: the noise seed of that utterance.
fn utterance_seed(text: &str, voice: &Voice) -> c_uint {
    let key = format!(
        "{text}\u{0}{}\u{0}{}\u{0}{}\u{0}{}\u{0}{}",
        voice.name, voice.rate, voice.pitch, voice.range, voice.volume
    );
    let mut h = 0x811c_9dc5u32;
    for b in key.bytes() {
        h ^= b as u32;
        h = h.wrapping_mul(0x0100_0193);
    }
    h
}

impl Espeak {
    pub fn new() -> Result<Self, EspeakError> {
        let mut last = String::new();
        for name in ["libespeak-ng.so.1", "libespeak-ng.so", "libespeak-ng.dylib"] {
            // SAFETY: loading a well-known C library whose initialisers have no preconditions.
            match unsafe { Library::new(name) } {
                Ok(lib) => {
                    let _g = LOCK.lock().unwrap_or_else(|p| p.into_inner());
                    // SAFETY: signatures as declared in speak_lib.h.
                    let rate = unsafe {
                        let init: Symbol<
                            unsafe extern "C" fn(c_int, c_int, *const c_char, c_int) -> c_int,
                        > = lib
                            .get(b"espeak_Initialize\0")
                            .map_err(|e| EspeakError::Library(e.to_string()))?;
                        let rate = init(
                            AUDIO_OUTPUT_SYNCHRONOUS,
                            200,
                            std::ptr::null(),
                            INITIALIZE_PHONEME_EVENTS | INITIALIZE_DONT_EXIT,
                        );
                        let set_cb: Symbol<unsafe extern "C" fn(Callback)> = lib
                            .get(b"espeak_SetSynthCallback\0")
                            .map_err(|e| EspeakError::Library(e.to_string()))?;
                        set_cb(on_synth);
                        rate
                    };
                    if rate <= 0 {
                        return Err(EspeakError::Call(format!(
                            "espeak_Initialize failed ({rate}); is espeak-ng-data installed?"
                        )));
                    }
                    return Ok(Self {
                        lib,
                        sample_rate: rate as u32,
                    });
                }
                Err(e) => last = e.to_string(),
            }
        }
        Err(EspeakError::Library(last))
    }

    pub fn sample_rate(&self) -> u32 {
        self.sample_rate
    }

    /// Speaks `text` with `voice`; returns the audio and the phoneme start times.
    pub fn speak(&self, text: &str, voice: &Voice) -> Result<Utterance, EspeakError> {
        let _g = LOCK.lock().unwrap_or_else(|p| p.into_inner());
        let ctext =
            CString::new(text).map_err(|_| EspeakError::Call("text contains NUL".into()))?;
        let cvoice = CString::new(voice.name.as_str())
            .map_err(|_| EspeakError::Call("voice name".into()))?;
        let sym = |e: libloading::Error| EspeakError::Library(e.to_string());
        *CAPTURE.lock().unwrap_or_else(|p| p.into_inner()) = Some(Capture::default());
        // SAFETY: signatures as declared in speak_lib.h; strings outlive the calls.
        unsafe {
            // eSpeak's breath noise comes from the C library's `rand()`: seeding it per
            // utterance makes every clip's audio independent of what was spoken before it
            // (otherwise a clip's samples depend on the generation order).
            srand(utterance_seed(text, voice));
            let set_voice: Symbol<unsafe extern "C" fn(*const c_char) -> c_int> =
                self.lib.get(b"espeak_SetVoiceByName\0").map_err(sym)?;
            if set_voice(cvoice.as_ptr()) != 0 {
                return Err(EspeakError::Call(format!("unknown voice {:?}", voice.name)));
            }
            let set_param: Symbol<unsafe extern "C" fn(c_int, c_int, c_int) -> c_int> =
                self.lib.get(b"espeak_SetParameter\0").map_err(sym)?;
            for (p, v) in [
                (PARAM_RATE, voice.rate),
                (PARAM_VOLUME, voice.volume),
                (PARAM_PITCH, voice.pitch),
                (PARAM_RANGE, voice.range),
            ] {
                set_param(p, v, 0);
            }
            type SynthFn = unsafe extern "C" fn(
                *const c_void,
                usize,
                c_uint,
                c_int,
                c_uint,
                c_uint,
                *mut c_uint,
                *mut c_void,
            ) -> c_int;
            let synth: Symbol<SynthFn> = self.lib.get(b"espeak_Synth\0").map_err(sym)?;
            let bytes = CStr::to_bytes_with_nul(&ctext);
            let rc = synth(
                ctext.as_ptr() as *const c_void,
                bytes.len(),
                0,
                POS_CHARACTER,
                0,
                CHARS_UTF8,
                std::ptr::null_mut(),
                std::ptr::null_mut(),
            );
            if rc != 0 {
                return Err(EspeakError::Call(format!("espeak_Synth returned {rc}")));
            }
            let sync: Symbol<unsafe extern "C" fn() -> c_int> =
                self.lib.get(b"espeak_Synchronize\0").map_err(sym)?;
            sync();
        }
        let cap = CAPTURE
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .take()
            .unwrap_or_default();
        Ok(Utterance {
            samples: cap.samples,
            sample_rate: self.sample_rate,
            phonemes: cap.phonemes,
        })
    }
}
