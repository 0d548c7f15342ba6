//! The conditional hierarchical VQ-VAE of "Emotion-controllable 3D Talking Face Generation with
//! Hierarchical Disentanglement-guided VQ-VAE" (Chen, Sun, Zhu), on burn.
//!
//! Stage 1 ([`Stage1`]) learns a two-level discrete prior of face motion, conditioned on
//! identity and text. The crate takes tensors — face parameters `(B, T, 103)`, valid lengths,
//! identity `(B, n_ids)`, text embedding `(B, text_dim)` — never files.

// Index loops read more clearly than iterator chains in the numeric code here.
#![allow(clippy::needless_range_loop)]

pub mod attention;
pub mod blocks;
pub mod checkpoint;
pub mod config;
pub mod device_check;
pub mod encoder;
pub mod flops;
pub mod fused;
pub mod generator;
pub mod inference;
pub mod loader;
pub mod losses;
pub mod nearest;
pub mod progress;
pub mod quantizer;
pub mod stage1;
pub mod stage2;
pub mod train;
pub mod trainer;
pub mod transformer;

pub use blocks::Text;
pub use config::{ConfigError, Preset, Stage1Config, Variant};
pub use encoder::{Decoder, Encoder};
pub use generator::{GenerateError, Generator, Request, Stream, TextInput, TextKey};
pub use losses::{LossWeights, Losses};
pub use quantizer::{CodeUsage, Quantizer};
pub use stage1::{Batch, Stage1, Stage1Output};
pub use stage2::{Stage2, Stage2Batch, Stage2Config};
pub use transformer::{Transformer, TransformerConfig};

/// The compute backend a run names: `flex` (the CPU, always built) or `wgpu` (a GPU, with
/// the crate's `wgpu` feature). `cpu` is read as `flex`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Backend {
    #[serde(alias = "cpu")]
    Flex,
    Wgpu,
}

impl Backend {
    pub const ALL: [Backend; 2] = [Backend::Flex, Backend::Wgpu];

    /// The name on the command line and in `run.json`.
    pub fn name(self) -> &'static str {
        match self {
            Backend::Flex => "flex",
            Backend::Wgpu => "wgpu",
        }
    }

    /// The device, or why this build has none for the backend.
    pub fn device(self) -> Result<burn::tensor::Device, String> {
        match self {
            Backend::Flex => Ok(burn::tensor::Device::flex()),
            #[cfg(feature = "wgpu")]
            Backend::Wgpu => Ok(burn::tensor::Device::wgpu(Default::default())),
            #[cfg(not(feature = "wgpu"))]
            Backend::Wgpu => {
                Err("this build has no wgpu backend: rebuild with `--features vqvae2/wgpu`".into())
            }
        }
    }
}

impl std::fmt::Display for Backend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Backend {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "cpu" => Ok(Backend::Flex),
            _ => Self::ALL
                .into_iter()
                .find(|b| b.name() == s)
                .ok_or_else(|| format!("unknown backend {s:?}: expected flex or wgpu")),
        }
    }
}

/// Whether `device` is flex (the CPU backend), with or without autodiff: where the host
/// kernels of this crate run instead of tensor ops.
pub fn on_flex(device: &burn::tensor::Device) -> bool {
    device.clone().without_autodiff() == burn::tensor::Device::flex()
}

/// Runs `f` on a thread of rayon's pool, or inline when already on one, with the pool's other
/// threads kept awake meanwhile.
///
/// The host kernels and flex split their work with rayon. Called from a thread outside the
/// pool, every parallel region injects its job, wakes the pool's threads and puts the caller
/// to sleep until they are done: two futex round trips per region, each a wake-up of a halted
/// vCPU on a virtual machine. From inside the pool the caller works on one half itself while
/// the other thread, usually still spinning from the last region, takes the other. Measured on
/// the B = 1 stage-1 forward of the paper's size (`strace -c -f`): 321 futex calls per
/// forward outside the pool, 25 inside. The inference entry points ([`Stage1::forward`],
/// [`Generator::generate`], [`Stream::push`]) go through this; a caller already on the pool
/// pays nothing.
///
/// Between regions an idle pool thread still goes to sleep, and its vCPU halts. On a shared
/// host the hypervisor then gives that core to someone else, and the next region waits for
/// it back: interleaved runs on a loaded host saw 20–34 % of vqface's CPU time stolen
/// against 1–16 % of PyTorch's, whose OpenMP threads spin. So while `f` runs, every other pool
/// thread runs a [`keeper`] that takes the pool's jobs as soon as they appear and sleeps only
/// after [`KEEPER_IDLE`] without one. In runs interleaved with runs without it (README,
/// Benchmarks, "fifth session"), the stolen share fell from 6–17 % to 0.1–4 % and the B = 1
/// forward and generation took 0.64–0.93× of the time (median 0.81×). `VQFACE_SPIN=0` turns
/// the keepers off.
pub fn in_pool<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    if rayon::current_thread_index().is_some() {
        return f();
    }
    rayon::scope(|_| {
        // Detached: the call returns as soon as `f` has, even when a keeper is in the middle
        // of a job of another call (a server's concurrent request).
        let done = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        if spin_enabled() {
            let caller = rayon::current_thread_index();
            for _ in 1..rayon::current_num_threads() {
                let done = done.clone();
                rayon::spawn(move || keeper(&done, caller));
            }
        }
        // Set however `f` ends (a panic too), so that the keepers stop.
        let _done = SetOnDrop(done);
        f()
    })
}

/// Sets its flag when dropped.
struct SetOnDrop(std::sync::Arc<std::sync::atomic::AtomicBool>);

impl Drop for SetOnDrop {
    fn drop(&mut self) {
        self.0.store(true, std::sync::atomic::Ordering::Release);
    }
}

/// How long a [`keeper`] goes without finding a job before it lets its thread sleep: longer
/// than the serial stretches between the parallel regions of one inference call (with 0.5 ms
/// the stolen share did not fall; with 5 ms it did), short enough that a long serial stretch
/// (a training run's logging, checkpoints) gives the core back.
pub const KEEPER_IDLE: std::time::Duration = std::time::Duration::from_millis(5);

/// Keepers running now (for the tests: every one ends with its call).
static LIVE_KEEPERS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

/// `VQFACE_SPIN` unset, or anything but `0`.
fn spin_enabled() -> bool {
    static ON: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *ON.get_or_init(|| std::env::var("VQFACE_SPIN").map_or(true, |v| v.trim() != "0"))
}

/// Runs the pool's pending jobs until `done`, or until it has found none for [`KEEPER_IDLE`].
/// On the caller's own thread (which can pick this job up itself while it waits in a join) it
/// returns at once: there it would hold up the very call it waits for.
fn keeper(done: &std::sync::atomic::AtomicBool, caller: Option<usize>) {
    if rayon::current_thread_index() == caller {
        return;
    }
    LIVE_KEEPERS.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
    struct Leave;
    impl Drop for Leave {
        fn drop(&mut self) {
            LIVE_KEEPERS.fetch_sub(1, std::sync::atomic::Ordering::SeqCst);
        }
    }
    let _leave = Leave;
    let mut idle_since = std::time::Instant::now();
    while !done.load(std::sync::atomic::Ordering::Acquire) {
        match rayon::yield_now() {
            Some(rayon::Yield::Executed) => idle_since = std::time::Instant::now(),
            _ => {
                if idle_since.elapsed() > KEEPER_IDLE {
                    return;
                }
                std::hint::spin_loop();
            }
        }
    }
}

/// A tensor's values on the host as `f32` (every float tensor of the model converts).
pub fn host<const D: usize>(t: burn::tensor::Tensor<D>) -> Vec<f32> {
    t.into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .expect("float tensor converts to f32")
}

/// An integer tensor's values on the host as `usize` (codes, indices: never negative).
pub fn host_codes<const D: usize>(t: burn::tensor::Tensor<D, burn::tensor::Int>) -> Vec<usize> {
    t.into_data()
        .convert::<i64>()
        .try_into_vec::<i64>()
        .expect("int tensor converts to i64")
        .into_iter()
        .map(|v| v as usize)
        .collect()
}

#[cfg(test)]
mod tests {
    #[test]
    fn in_pool_runs_on_a_pool_thread_and_returns_the_value() {
        // From outside the pool it moves there; from inside it stays on the same thread.
        assert_eq!(rayon::current_thread_index(), None);
        let (index, nested) = super::in_pool(|| {
            let here = rayon::current_thread_index();
            (here, super::in_pool(rayon::current_thread_index))
        });
        assert!(index.is_some());
        assert_eq!(nested, index);
        assert_eq!(super::in_pool(|| 6 * 7), 42);
    }

    /// While a call runs, the pool's other threads run keepers; each ends with its call (also
    /// one that panicked, whose panic reaches the caller), and the pool works afterwards.
    #[test]
    fn keepers_run_during_a_call_and_end_with_it() {
        use rayon::prelude::*;
        use std::sync::atomic::Ordering;
        let live = || super::LIVE_KEEPERS.load(Ordering::SeqCst);
        let wait_for_none = || {
            let start = std::time::Instant::now();
            while live() != 0 {
                assert!(
                    start.elapsed() < std::time::Duration::from_secs(5),
                    "{} keepers still running after their call returned",
                    live()
                );
                std::thread::yield_now();
            }
        };
        // Calls with parallel work until one has seen a keeper (the caller's own thread may
        // take a call's keeper job itself, which then ends at once).
        let mut seen = 0;
        for _ in 0..50 {
            seen = super::in_pool(|| {
                let start = std::time::Instant::now();
                let mut seen = 0;
                while seen == 0 && start.elapsed() < std::time::Duration::from_millis(100) {
                    let s: u64 = (0..100_000u64).into_par_iter().sum();
                    assert_eq!(s, 4_999_950_000);
                    seen = live();
                }
                seen
            });
            if seen > 0 {
                break;
            }
        }
        if rayon::current_num_threads() > 1 && super::spin_enabled() {
            assert!(seen >= 1, "no keeper ran during the call");
        }
        wait_for_none();
        let r = std::panic::catch_unwind(|| super::in_pool(|| -> u64 { panic!("boom") }));
        assert!(r.is_err(), "the panic reaches the caller");
        wait_for_none();
        let s: u64 = super::in_pool(|| (0..10_000u64).into_par_iter().sum());
        assert_eq!(s, 49_995_000);
        wait_for_none();
    }
}
