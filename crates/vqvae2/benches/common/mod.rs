//! The PyTorch reference's clean-call rule (`timeit` and `wait_quiet` in
//! `../shared/bench/torch_reference.py`), applied to the benches that `tools/bench.sh` sets
//! beside it, so that both sides of a ratio are measured by the same rule.
//!
//! A call is kept when other processes and the hypervisor (steal time) used at most
//! max(2 jiffies, 0.15 × the call's duration) of CPU while it ran. After a discarded call the
//! bench waits until other processes use under 0.15 cores over 5 s (at most 30 min), re-warms
//! with one call and goes on, with at most 6 × the calls criterion asked for; past that the
//! discarded calls are counted in (`counted_unclean`, which the report prints). Each bench's
//! kept and discarded calls go to `criterion/GROUP/BENCH/quiet_gate.json` for
//! `tools/bench_report.py`.
//! `VQFACE_BENCH_NO_WAIT=1` keeps every call (the reference's `--no-wait`).
//!
//! Written here rather than taken from a crate: it must read `/proc` exactly as the reference
//! script does, which no benchmarking crate offers.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use criterion::Bencher;

const THRESHOLD: f64 = 0.15;
const WINDOW: Duration = Duration::from_secs(5);
const MAX_WAIT: Duration = Duration::from_secs(1800);
/// Clock ticks per second of `/proc` (`sysconf(_SC_CLK_TCK)`, 100 on Linux).
const HZ: f64 = 100.0;

/// (time, the machine's busy jiffies, this process's jiffies), as the reference's `_cpu_snapshot`.
fn snapshot() -> Option<(Instant, u64, u64)> {
    let stat = std::fs::read_to_string("/proc/stat").ok()?;
    let v: Vec<u64> = stat
        .lines()
        .next()?
        .split_whitespace()
        .skip(1)
        .take(8)
        .filter_map(|x| x.parse().ok())
        .collect();
    // user nice system irq softirq steal
    let busy = v[0] + v[1] + v[2] + v[5] + v[6] + v[7];
    let me = std::fs::read_to_string("/proc/self/stat").ok()?;
    let f: Vec<u64> = me
        .rsplit_once(')')?
        .1
        .split_whitespace()
        .skip(11)
        .take(2)
        .filter_map(|x| x.parse().ok())
        .collect();
    Some((Instant::now(), busy, f[0] + f[1]))
}

/// Jiffies used by others (processes and steal) between two snapshots.
fn others(a: (Instant, u64, u64), b: (Instant, u64, u64)) -> u64 {
    (b.1 - a.1).saturating_sub(b.2 - a.2)
}

fn enabled() -> bool {
    std::env::var_os("VQFACE_BENCH_NO_WAIT").is_none_or(|v| v == "0") && snapshot().is_some()
}

/// Blocks until others use under [`THRESHOLD`] cores over a [`WINDOW`]; the time waited.
fn wait_quiet() -> Duration {
    let t0 = Instant::now();
    loop {
        let Some(a) = snapshot() else {
            return t0.elapsed();
        };
        std::thread::sleep(WINDOW);
        let Some(b) = snapshot() else {
            return t0.elapsed();
        };
        let cores = others(a, b) as f64 / HZ / (b.0 - a.0).as_secs_f64();
        if cores < THRESHOLD || t0.elapsed() > MAX_WAIT {
            return t0.elapsed();
        }
    }
}

#[derive(Default, Clone, serde::Serialize)]
struct Gate {
    kept: u64,
    discarded: u64,
    waited_s: f64,
    /// Calls counted in although unclean, after 6 × the calls asked for.
    counted_unclean: u64,
}

/// Each bench's counts; criterion calls a bench's routine once per warm-up round and sample.
static GATES: Mutex<BTreeMap<String, Gate>> = Mutex::new(BTreeMap::new());

fn update(id: &str, change: impl FnOnce(&mut Gate)) {
    let mut gates = GATES.lock().unwrap_or_else(|e| e.into_inner());
    let gate = gates.entry(id.to_string()).or_default();
    change(gate);
    write(id, gate);
}

/// `b.iter(f)` under the clean-call rule; `id` is criterion's `GROUP/BENCH` path.
pub fn iter<O>(b: &mut Bencher<'_>, id: &str, mut f: impl FnMut() -> O) {
    if !enabled() {
        b.iter(f);
        return;
    }
    let first = !GATES
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .contains_key(id);
    if first {
        let waited = wait_quiet().as_secs_f64();
        update(id, |g| g.waited_s += waited);
    }
    b.iter_custom(|iters| {
        let (mut kept, mut total, mut dirty) = (0u64, Duration::ZERO, Vec::new());
        let mut waited = 0.0;
        let mut attempts = 0;
        while kept < iters && attempts < 6 * iters.max(1) {
            attempts += 1;
            let a = snapshot().expect("/proc was read before");
            let t = Instant::now();
            std::hint::black_box(f());
            let dt = t.elapsed();
            let b = snapshot().expect("/proc was read before");
            if others(a, b) as f64 <= (THRESHOLD * dt.as_secs_f64() * HZ).max(2.0) {
                kept += 1;
                total += dt;
            } else {
                dirty.push(dt);
                waited += wait_quiet().as_secs_f64();
                std::hint::black_box(f());
            }
        }
        // Out of attempts: the discarded calls make up the count, as the reference does.
        let unclean = (iters - kept) as usize;
        total += dirty.iter().take(unclean).sum::<Duration>();
        update(id, |g| {
            g.kept += kept;
            g.discarded += dirty.len() as u64;
            g.waited_s += waited;
            g.counted_unclean += unclean.min(dirty.len()) as u64;
        });
        total
    });
}

/// Where criterion keeps `id`'s reports, as criterion finds it.
fn report_dir(id: &str) -> PathBuf {
    let home = std::env::var_os("CRITERION_HOME")
        .map(PathBuf::from)
        .or_else(|| {
            std::env::var_os("CARGO_TARGET_DIR").map(|t| PathBuf::from(t).join("criterion"))
        })
        .unwrap_or_else(|| PathBuf::from("target/criterion"));
    home.join(id)
}

fn write(id: &str, gate: &Gate) {
    let dir = report_dir(id);
    if std::fs::create_dir_all(&dir).is_ok()
        && let Ok(text) = serde_json::to_string_pretty(gate)
    {
        let _ = std::fs::write(dir.join("quiet_gate.json"), text);
    }
}

/// Records the floating-point operations of one call of `id` (counted by [`vqvae2::flops`]
/// from the model's shapes) as `criterion/GROUP/BENCH/flops.json`, for the roofline columns of
/// `tools/bench_report.py`.
pub fn record_flops(id: &str, flops: f64) {
    let dir = report_dir(id);
    if std::fs::create_dir_all(&dir).is_ok() {
        let text = format!("{{\"flops\": {flops}}}\n");
        let _ = std::fs::write(dir.join("flops.json"), text);
    }
}
