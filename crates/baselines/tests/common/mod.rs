//! Shared by the baselines' test files.

/// burn's seed is per device and process-wide: tests that seed it or train (dropout) hold
/// this so parallel tests cannot reseed each other's streams mid-run.
static SEEDED: std::sync::Mutex<()> = std::sync::Mutex::new(());

pub fn seeded() -> std::sync::MutexGuard<'static, ()> {
    SEEDED.lock().unwrap_or_else(|e| e.into_inner())
}
