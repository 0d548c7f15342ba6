//! How a face follows speech that has no 3D ground truth (a user's own recording): the
//! audio's loudness per face frame, its pauses, and a lagged correlation of the jaw with the
//! loudness. Nothing here knows about models; the audio is mono samples at any rate.

use crate::sync::pearson;

/// The lowest level a frame is given (dBFS), so digital silence stays finite.
pub const FLOOR_DB: f64 = -100.0;

/// Per face frame, the RMS level (dBFS, at least [`FLOOR_DB`]) of the samples the frame
/// covers: frame `f` spans `[f·rate/fps, (f+1)·rate/fps)`, cut to the audio's end; a frame
/// past the end is at the floor.
pub fn frame_db(audio: &[f32], rate: u32, fps: u32, frames: usize) -> Vec<f64> {
    let at = |f: usize| ((f as u64 * rate as u64) / fps.max(1) as u64) as usize;
    (0..frames)
        .map(|f| {
            let (a, b) = (at(f).min(audio.len()), at(f + 1).min(audio.len()));
            if b <= a {
                return FLOOR_DB;
            }
            let power = audio[a..b].iter().map(|&x| (x as f64).powi(2)).sum::<f64>();
            let rms = (power / (b - a) as f64).sqrt();
            (20.0 * rms.max(1e-300).log10()).max(FLOOR_DB)
        })
        .collect()
}

/// How [`pauses`] tells a pause from speech.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct PauseRule {
    /// A frame is quiet below the speech level minus this many dB; the speech level is the
    /// 95th percentile of the frames' levels (a click does not raise it).
    pub below_speech_db: f64,
    /// A pause is a run of at least this many quiet frames.
    pub min_frames: usize,
    /// Frames at each end of a pause that are not counted (the mouth takes time to close and
    /// opens before the sound starts).
    pub margin: usize,
}

impl Default for PauseRule {
    /// 30 dB under speech, at least 6 frames (240 ms at 25 fps), 2 frames (80 ms) off each
    /// side: the pauses between sentences of edited recordings are 0.25 to 1 s long.
    fn default() -> Self {
        Self {
            below_speech_db: 30.0,
            min_frames: 6,
            margin: 2,
        }
    }
}

/// The `q`-quantile of `x` by the nearest-rank rule (`None` when empty).
fn quantile(x: &[f64], q: f64) -> Option<f64> {
    let mut s = x.to_vec();
    s.sort_by(f64::total_cmp);
    let i = ((q * s.len() as f64).ceil() as usize).clamp(1, s.len().max(1)) - 1;
    s.get(i).copied()
}

/// The level under which a frame is quiet (see [`PauseRule::below_speech_db`]).
pub fn quiet_level(db: &[f64], rule: &PauseRule) -> f64 {
    quantile(db, 0.95).unwrap_or(FLOOR_DB) - rule.below_speech_db
}

/// Which frames are inside a pause: runs of ≥ `min_frames` quiet frames, less `margin` frames
/// at each end (leading and trailing silence included).
pub fn pauses(db: &[f64], rule: &PauseRule) -> Vec<bool> {
    let level = quiet_level(db, rule);
    let mut out = vec![false; db.len()];
    let mut f = 0;
    while f < db.len() {
        if db[f] >= level {
            f += 1;
            continue;
        }
        let start = f;
        while f < db.len() && db[f] < level {
            f += 1;
        }
        if f - start >= rule.min_frames {
            let (a, b) = (start + rule.margin, f.saturating_sub(rule.margin));
            for p in out.iter_mut().take(b).skip(a) {
                *p = true;
            }
        }
    }
    out
}

/// The loudness a jaw is correlated with: the frames' levels raised to the quiet level, so
/// the depth of a silence (a noise floor at −60 or digital zero) does not count.
pub fn envelope(db: &[f64], rule: &PauseRule) -> Vec<f64> {
    let level = quiet_level(db, rule);
    db.iter().map(|&d| d.max(level)).collect()
}

/// The best Pearson correlation of `jaw[t]` with `loud[t + lag]` over lags in
/// `−max_lag..=max_lag` frames (a positive lag: the jaw moves that many frames before the
/// sound), on the frames both have; `None` when no lag gives a correlation.
pub fn lagged_correlation(jaw: &[f64], loud: &[f64], max_lag: usize) -> Option<(i64, f64)> {
    let n = jaw.len().min(loud.len());
    let mut best: Option<(i64, f64)> = None;
    for lag in -(max_lag as i64)..=max_lag as i64 {
        let (j, l) = if lag >= 0 {
            let k = lag as usize;
            (&jaw[..n.saturating_sub(k)], &loud[k.min(n)..n])
        } else {
            let k = (-lag) as usize;
            (&jaw[k.min(n)..n], &loud[..n.saturating_sub(k)])
        };
        if let Some(r) = pearson(j, l)
            && best.is_none_or(|(_, b)| r > b)
        {
            best = Some((lag, r));
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_levels_by_hand() {
        // 4 samples a frame: [0.5 ×4] is −6.0206 dB; a square wave of ±0.1 is −20 dB; zeros
        // and the frame past the end sit at the floor.
        let mut a = vec![0.5f32; 4];
        a.extend([0.1, -0.1, 0.1, -0.1]);
        a.extend([0.0; 4]);
        let db = frame_db(&a, 100, 25, 4);
        assert!((db[0] + 6.020_599_913_279_624).abs() < 1e-9, "{db:?}");
        assert!((db[1] + 20.0).abs() < 1e-6, "{db:?}");
        assert_eq!(db[2], FLOOR_DB);
        assert_eq!(db[3], FLOOR_DB);
    }

    #[test]
    fn pauses_keep_long_quiet_runs_less_their_margins() {
        let rule = PauseRule {
            below_speech_db: 30.0,
            min_frames: 4,
            margin: 1,
        };
        // Speech at −10 dB, a 3-frame dip (too short), a 6-frame pause, trailing silence of 5.
        let mut db = vec![-10.0; 5];
        db.extend([-80.0; 3]);
        db.extend([-10.0; 4]);
        db.extend([-80.0; 6]);
        db.extend([-10.0; 3]);
        db.extend([-90.0; 5]);
        let p = pauses(&db, &rule);
        let idx: Vec<usize> = (0..p.len()).filter(|&i| p[i]).collect();
        assert_eq!(idx, vec![13, 14, 15, 16, 22, 23, 24]);
        let env = envelope(&db, &rule);
        assert_eq!(env[5], -40.0);
        assert_eq!(env[0], -10.0);
    }

    #[test]
    fn lag_is_found_and_signed() {
        // The jaw leads the loudness by 2 frames: jaw[t] = loud[t + 2].
        let loud: Vec<f64> = (0..40).map(|t| ((t * t) % 7) as f64).collect();
        let jaw: Vec<f64> = (0..40)
            .map(|t| loud.get(t + 2).copied().unwrap_or(0.0))
            .collect();
        let (lag, r) = lagged_correlation(&jaw, &loud, 4).unwrap();
        assert_eq!(lag, 2);
        assert!((r - 1.0).abs() < 1e-12, "{r}");
        assert_eq!(lagged_correlation(&[1.0; 5], &loud, 2), None);
    }
}
