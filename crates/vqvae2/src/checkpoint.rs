//! A run folder: its files (config, log, state, checkpoints), the lock one training process
//! holds, atomic writes, and the epoch commit that a killed run resumes from.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::optim::ModuleOptimizer;
use burn::tensor::Bytes;
use serde::{Deserialize, Serialize};

use crate::loader::{load_model_bytes, model_bytes};
use crate::trainer::{TrainError, io};

/// What a run directory's `state.json` records after each completed epoch.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Default)]
pub struct RunState {
    /// Completed epochs.
    pub epoch: usize,
    /// Optimiser steps taken.
    pub step: u64,
    pub best_val: Option<f64>,
    pub best_epoch: Option<usize>,
    /// Validation stopped improving for the recipe's `patience` epochs: the run is over with
    /// fewer epochs than its recipe's (absent in runs from before early stopping).
    #[serde(default)]
    pub stopped_early: bool,
    pub last_val: Option<f64>,
    /// The recipe's time budget ran out: the run is over with the epochs it reached.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub out_of_time: bool,
}

/// Options that are not part of the model's recipe.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Continue the run from its last committed epoch when it has one (else start it).
    pub resume: bool,
    /// Stop (as if killed) after this many steps in total, without a checkpoint. For tests of
    /// resume after an interruption.
    pub stop_after_steps: Option<u64>,
    pub quiet: bool,
}

impl RunOptions {
    /// No progress bars or log lines (tests, and callers with their own reporting).
    pub fn quiet() -> Self {
        Self {
            quiet: true,
            ..Self::default()
        }
    }

    /// These options, resuming the run when `resume`.
    pub fn resuming(&self, resume: bool) -> Self {
        Self {
            resume,
            ..self.clone()
        }
    }
}

/// File layout of a run directory.
pub struct RunDir {
    pub root: PathBuf,
}

impl RunDir {
    pub fn new(root: impl Into<PathBuf>) -> Self {
        Self { root: root.into() }
    }
    pub fn config(&self) -> PathBuf {
        self.root.join("config.json")
    }
    pub fn log(&self) -> PathBuf {
        self.root.join("log.csv")
    }
    pub fn state(&self) -> PathBuf {
        self.root.join("state.json")
    }
    pub fn last_model(&self) -> PathBuf {
        self.root.join("last.bpk")
    }
    pub fn last_optim(&self) -> PathBuf {
        self.root.join("last.optim")
    }
    pub fn best_model(&self) -> PathBuf {
        self.root.join("best.bpk")
    }
}

/// An exclusive lock on a run directory, held while a process trains into it: `DIR/lock`
/// holds the owner's pid and is removed on drop. A lock whose process is gone (no
/// `/proc/PID`) is stale and taken over.
#[derive(Debug)]
pub struct RunLock {
    path: PathBuf,
}

impl RunLock {
    pub fn acquire(dir: &Path) -> Result<Self, TrainError> {
        let path = dir.join("lock");
        for _ in 0..2 {
            match fs::OpenOptions::new()
                .write(true)
                .create_new(true)
                .open(&path)
            {
                Ok(mut f) => {
                    writeln!(f, "{}", std::process::id()).map_err(|e| io(&path, e))?;
                    return Ok(Self { path });
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    let holder = fs::read_to_string(&path).unwrap_or_default();
                    let pid: Option<u32> = holder.trim().parse().ok();
                    let alive = match pid {
                        Some(p) => {
                            Path::new(&format!("/proc/{p}")).exists() || !cfg!(target_os = "linux")
                        }
                        None => false,
                    };
                    if alive {
                        return Err(TrainError::Config(format!(
                            "{} is in use by another training process (pid {}); wait for it to \
                             finish, or remove {} if that process is gone",
                            dir.display(),
                            holder.trim(),
                            path.display()
                        )));
                    }
                    // Stale: its process is gone (or it never wrote a pid).
                    fs::remove_file(&path).map_err(|e| io(&path, e))?;
                }
                Err(e) => return Err(io(&path, e)),
            }
        }
        Err(io(&path, "could not take the lock"))
    }
}

impl Drop for RunLock {
    fn drop(&mut self) {
        let _ = fs::remove_file(&self.path);
    }
}

/// Writes `bytes` to `path` through a temporary file and a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), TrainError> {
    formats::write_atomic(path, bytes).map_err(|e| io(path, e))
}

/// A fresh run: its config.json and a log with only the header.
pub(crate) fn start_run(
    run: &RunDir,
    cfg: &serde_json::Value,
    header: &str,
) -> Result<(), TrainError> {
    write_atomic(
        &run.config(),
        serde_json::to_string_pretty(cfg).expect("json").as_bytes(),
    )?;
    write_atomic(&run.log(), format!("{header}\n").as_bytes())
}

pub(crate) fn resume_err(run: &RunDir, reason: String) -> TrainError {
    TrainError::Resume {
        path: run.root.clone(),
        reason,
    }
}

/// Reads what resuming needs: the run's config.json (`check` refuses a different model before
/// any weights are read), state.json, the last weights into `model`, the optimiser state;
/// drops log rows past the saved step.
pub(crate) fn resume_from<M: Module>(
    run: &RunDir,
    model: &mut M,
    optim: ModuleOptimizer,
    check: impl Fn(&serde_json::Value) -> Result<(), TrainError>,
) -> Result<(RunState, ModuleOptimizer), TrainError> {
    let bad = |reason: String| resume_err(run, reason);
    let saved: serde_json::Value =
        serde_json::from_slice(&fs::read(run.config()).map_err(|e| io(&run.config(), e))?)
            .map_err(|e| bad(format!("config.json: {e}")))?;
    check(&saved)?;
    let state: RunState =
        serde_json::from_slice(&fs::read(run.state()).map_err(|e| io(&run.state(), e))?)
            .map_err(|e| bad(format!("state.json: {e}")))?;
    // An interruption between an epoch's files and its state.json leaves them pending.
    settle_pending(run, state.epoch)?;
    let bytes = fs::read(run.last_model()).map_err(|e| io(&run.last_model(), e))?;
    load_model_bytes(model, bytes).map_err(|e| bad(format!("last.bpk: {e}")))?;
    let ob = fs::read(run.last_optim()).map_err(|e| io(&run.last_optim(), e))?;
    let optim = optim
        .from_bytes(Bytes::from_bytes_vec(ob))
        .map_err(|e| bad(format!("last.optim: {e:?}")))?;
    truncate_log(&run.log(), state.step)?;
    Ok((state, optim))
}

/// Where epoch `epoch`'s version of a checkpoint file waits for its commit: `NAME.eEPOCH`.
fn pending_path(path: &Path, epoch: usize) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(format!(".e{epoch}"));
    path.with_file_name(name)
}

/// Finishes or undoes an interrupted checkpoint: each file's pending version of the
/// committed epoch (state.json's) is moved into place, any other pending version (an epoch
/// whose state.json was never written, or a half-written temporary) is removed.
pub(crate) fn settle_pending(run: &RunDir, committed: usize) -> Result<(), TrainError> {
    let Ok(entries) = fs::read_dir(&run.root) else {
        return Ok(()); // nothing written yet
    };
    let mut names: Vec<PathBuf> = entries.flatten().map(|e| e.path()).collect();
    names.sort();
    for target in [run.last_model(), run.last_optim(), run.best_model()] {
        let stem = format!(
            "{}.e",
            target.file_name().unwrap_or_default().to_string_lossy()
        );
        for p in &names {
            let name = p.file_name().unwrap_or_default().to_string_lossy();
            let Some(rest) = name.strip_prefix(&stem) else {
                continue;
            };
            if rest.parse::<usize>().ok() == Some(committed) {
                fs::rename(p, &target).map_err(|e| io(p, e))?;
            } else {
                fs::remove_file(p).map_err(|e| io(p, e))?;
            }
        }
    }
    Ok(())
}

/// A test's stand-in for a kill at a chosen point of the checkpoint of epoch `epoch`:
/// `VQFACE_FAILPOINT=NAME@EPOCH` (or `NAME`, any epoch) ends the process there with exit
/// code 86, without unwinding, as SIGKILL would.
fn failpoint(name: &str, epoch: usize) {
    let Ok(v) = std::env::var("VQFACE_FAILPOINT") else {
        return;
    };
    let (at, when) = v.split_once('@').unwrap_or((v.as_str(), ""));
    if at == name && (when.is_empty() || when.parse() == Ok(epoch)) {
        std::process::exit(86);
    }
}

/// The end-of-epoch checkpoint as one commit: the weights (and `best` when validation
/// improved) and the optimiser are written as pending files first, then state.json, the
/// commit point, then they are moved into place. A kill anywhere leaves either the last
/// epoch's files or this one's, never this epoch's weights under the last one's state (which
/// a resume then trained an epoch further: one kill-and-resume run in nine differed).
pub(crate) fn save_epoch<M: Module>(
    run: &RunDir,
    model: &M,
    optim: &ModuleOptimizer,
    state: &mut RunState,
    val: Option<f64>,
) -> Result<(), TrainError> {
    let epoch = state.epoch;
    let mb = model_bytes(model).map_err(|e| io(&run.last_model(), e))?;
    let mut next = state.clone();
    if let Some(v) = val
        && state.best_val.is_none_or(|b| v < b)
    {
        write_atomic(&pending_path(&run.best_model(), epoch), &mb)?;
        next.best_val = Some(v);
        next.best_epoch = Some(epoch);
    }
    write_atomic(&pending_path(&run.last_model(), epoch), &mb)?;
    let ob = optim
        .into_bytes()
        .map_err(|e| io(&run.last_optim(), format!("{e:?}")))?;
    write_atomic(&pending_path(&run.last_optim(), epoch), &ob)?;
    failpoint("checkpoint-before-commit", epoch);
    write_atomic(
        &run.state(),
        serde_json::to_string_pretty(&next)
            .expect("json")
            .as_bytes(),
    )?;
    *state = next;
    failpoint("checkpoint-after-commit", epoch);
    settle_pending(run, epoch)
}

/// Drops CSV rows written after `step` (the part of an epoch an interruption lost).
pub(crate) fn truncate_log(path: &Path, step: u64) -> Result<(), TrainError> {
    let text = fs::read_to_string(path).map_err(|e| io(path, e))?;
    let mut out = String::new();
    for (i, line) in text.lines().enumerate() {
        let keep = i == 0
            || line
                .split(',')
                .nth(2)
                .and_then(|s| s.parse::<u64>().ok())
                .is_some_and(|s| s <= step);
        if keep {
            out.push_str(line);
            out.push('\n');
        }
    }
    write_atomic(path, out.as_bytes())
}
