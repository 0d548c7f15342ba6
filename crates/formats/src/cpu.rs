//! Which vector unit vqface's own host kernels use (the fused attention, the nearest-code
//! search, the FLAME blend): the best this CPU has, or a lower one that `VQFACE_CPU` asks for
//! (`avx2`, `portable`; `auto` or unset: the best), so that the AVX2 path can be measured on
//! an AVX-512 machine. It lives here, beside the other shared infrastructure, because both
//! `flame` and `vqvae2` dispatch on it. burn's matrix products (the gemm crate) choose their
//! own kernels and still use AVX-512 where the CPU has it.

use std::sync::OnceLock;

/// A vector unit, lowest first.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Level {
    /// The portable build's (SSE2 on x86-64).
    Portable,
    /// AVX2 with FMA.
    Avx2,
    /// AVX-512F (with AVX2 and FMA).
    Avx512,
}

impl Level {
    pub fn name(self) -> &'static str {
        match self {
            Level::Portable => "portable",
            Level::Avx2 => "avx2",
            Level::Avx512 => "avx512",
        }
    }
}

/// The level the kernels use: never above what this CPU has (so the dispatching `unsafe`
/// calls stay sound), chosen once per process. A `VQFACE_CPU` value that is not a level, or
/// asks for more than the CPU has, is said once on standard error and the CPU's best is used.
pub fn level() -> Level {
    static LEVEL: OnceLock<Level> = OnceLock::new();
    *LEVEL.get_or_init(|| {
        let best = detected();
        let asked = std::env::var("VQFACE_CPU").unwrap_or_default();
        match choose(&asked, best) {
            Ok(l) => l,
            Err(e) => {
                eprintln!("VQFACE_CPU={asked}: {e}; using {}", best.name());
                best
            }
        }
    })
}

/// What `VQFACE_CPU=asked` gives on a CPU whose best level is `best`.
pub fn choose(asked: &str, best: Level) -> Result<Level, String> {
    let want = match asked.trim() {
        "" | "auto" => return Ok(best),
        "avx512" => Level::Avx512,
        "avx2" => Level::Avx2,
        "portable" => Level::Portable,
        other => return Err(format!("{other:?} is not auto, avx512, avx2 or portable")),
    };
    if want > best {
        return Err(format!("this CPU has no {}", want.name()));
    }
    Ok(want)
}

/// The best level this CPU has.
pub fn detected() -> Level {
    #[cfg(target_arch = "x86_64")]
    {
        let v3 = std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma");
        if v3 && std::is_x86_feature_detected!("avx512f") {
            return Level::Avx512;
        }
        if v3 {
            return Level::Avx2;
        }
    }
    Level::Portable
}

#[cfg(test)]
mod tests {
    use super::{Level, choose};

    #[test]
    fn a_level_is_chosen_at_or_below_the_cpus() {
        assert_eq!(choose("", Level::Avx512), Ok(Level::Avx512));
        assert_eq!(choose("auto", Level::Avx2), Ok(Level::Avx2));
        assert_eq!(choose("avx2", Level::Avx512), Ok(Level::Avx2));
        assert_eq!(choose(" portable ", Level::Avx2), Ok(Level::Portable));
        let e = choose("avx512", Level::Avx2).unwrap_err();
        assert_eq!(e, "this CPU has no avx512");
        let e = choose("sse4", Level::Avx512).unwrap_err();
        assert!(
            e.contains("\"sse4\" is not auto, avx512, avx2 or portable"),
            "{e}"
        );
    }
}
