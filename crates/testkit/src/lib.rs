//! What the vqface crates' tests share, in one place instead of a copy per test folder. A
//! dev-dependency only, with no dependencies of its own.

use std::path::PathBuf;
use std::sync::{Mutex, MutexGuard};

/// The folder of real weights a test uses: `$ENV` when set, else `~/.cache/vqface/NAME`
/// (where `tools/setup.sh` puts them). It must hold `file`; otherwise the test fails with a
/// message saying how to fetch them (such tests never skip themselves).
pub fn weights_dir(env: &str, name: &str, file: &str) -> PathBuf {
    let dir = std::env::var_os(env).map(PathBuf::from).unwrap_or_else(|| {
        PathBuf::from(std::env::var_os("HOME").unwrap_or_else(|| "/root".into()))
            .join(".cache/vqface")
            .join(name)
    });
    assert!(
        dir.join(file).is_file(),
        "{}: {file} is missing; `bash tools/setup.sh` fetches it (or set {env})",
        dir.display()
    );
    dir
}

/// The largest absolute difference of two equally long slices (the lengths are asserted).
pub fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len(), "the compared slices differ in length");
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

/// burn's random numbers come from one process-wide generator (initialisation, dropout):
/// tests that seed it or train hold this guard, so tests running in parallel in one test
/// binary cannot reseed each other's streams mid-run.
pub fn seeded() -> MutexGuard<'static, ()> {
    static SEEDED: Mutex<()> = Mutex::new(());
    SEEDED.lock().unwrap_or_else(|e| e.into_inner())
}

/// Copies the folder tree `from` to `to` (a run or a corpus a test then damages).
pub fn copy_dir(from: &std::path::Path, to: &std::path::Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let dst = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &dst);
        } else {
            std::fs::copy(e.path(), &dst).unwrap();
        }
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn max_abs_diff_is_the_largest_gap() {
        assert_eq!(
            super::max_abs_diff(&[1.0, -2.0, 3.0], &[1.5, 1.0, 3.0]),
            3.0
        );
        assert_eq!(super::max_abs_diff(&[], &[]), 0.0);
    }

    #[test]
    #[should_panic(expected = "differ in length")]
    fn unequal_lengths_are_refused() {
        super::max_abs_diff(&[1.0], &[]);
    }
}
