//! The synthetic head's surface of revolution: cross-sections by height, the rows and columns
//! of its grid, and the facial relief along the normal.

use super::*;

/// Cross-section keyframes below the cranium: (y, half-width, front depth, back depth,
/// centre z). The first row is the widest section; the cranium above it is a superellipse cap.
pub(super) const PROFILE: [(f64, f64, f64, f64, f64); 9] = [
    (0.025, 0.078, 0.098, 0.100, -0.008),
    (-0.010, 0.075, 0.098, 0.095, -0.006),
    (-0.045, 0.068, 0.095, 0.087, -0.004),
    (-0.072, 0.057, 0.088, 0.076, -0.004),
    (-0.092, 0.050, 0.064, 0.068, -0.008),
    (-0.110, 0.049, 0.052, 0.062, -0.015),
    (-0.130, 0.050, 0.050, 0.062, NECK_Z),
    (-0.150, 0.052, 0.050, 0.063, NECK_Z),
    (-0.172, 0.053, 0.050, 0.064, NECK_Z),
];
/// Height of the top of the cranium.
pub(super) const CROWN_Y: f64 = 0.118;

/// Monotone cubic (Fritsch–Carlson) through `(x_k, f_k)` with `x` decreasing: C¹ and without
/// overshoot, so the lathe has neither terraces at the keyframes (a per-segment smoothstep has
/// zero slope at each one, which rendered as ridges) nor bulges between them.
fn monotone_cubic(xs: &[f64], fs: &[f64], x: f64) -> f64 {
    let n = xs.len();
    if x >= xs[0] {
        return fs[0];
    }
    if x <= xs[n - 1] {
        return fs[n - 1];
    }
    let secant = |k: usize| (fs[k + 1] - fs[k]) / (xs[k + 1] - xs[k]);
    let slope = |k: usize| {
        if k == 0 {
            // The widest section: horizontal, to meet the cranium cap smoothly.
            return 0.0;
        }
        if k == n - 1 {
            return secant(k - 1);
        }
        let (a, b) = (secant(k - 1), secant(k));
        if a * b <= 0.0 {
            0.0
        } else {
            2.0 * a * b / (a + b)
        }
    };
    let k = (0..n - 1)
        .find(|&k| x <= xs[k] && x >= xs[k + 1])
        .unwrap_or(n - 2);
    let h = xs[k + 1] - xs[k];
    let t = (x - xs[k]) / h;
    let (t2, t3) = (t * t, t * t * t);
    (2.0 * t3 - 3.0 * t2 + 1.0) * fs[k]
        + (t3 - 2.0 * t2 + t) * h * slope(k)
        + (-2.0 * t3 + 3.0 * t2) * fs[k + 1]
        + (t3 - t2) * h * slope(k + 1)
}

/// Section at height `y`: (half-width, front depth, back depth, centre z).
pub(super) fn profile(y: f64) -> (f64, f64, f64, f64) {
    let p = &PROFILE;
    if y > p[0].0 {
        // Cranium: a superellipse from the widest section to the crown (slope 0 at both ends
        // of the section's radius, so it joins the face below without a crease).
        let s = ((y - p[0].0) / (CROWN_Y - p[0].0)).clamp(0.0, 1.0);
        let n = 2.4;
        let r = (1.0 - s.powf(n)).max(0.0).powf(1.0 / n);
        return (p[0].1 * r, p[0].2 * r, p[0].3 * r, p[0].4 - 0.002 * s);
    }
    let xs: Vec<f64> = p.iter().map(|r| r.0).collect();
    let col = |f: fn(&(f64, f64, f64, f64, f64)) -> f64| {
        let fs: Vec<f64> = p.iter().map(f).collect();
        monotone_cubic(&xs, &fs, y)
    };
    (col(|r| r.1), col(|r| r.2), col(|r| r.3), col(|r| r.4))
}

/// Row heights: sparse over the cranium and neck, dense over the face.
pub(super) fn row_heights() -> Vec<f64> {
    let mut ys = Vec::new();
    let seg = |ys: &mut Vec<f64>, a: f64, b: f64, n: usize| {
        for i in 0..n {
            ys.push(a + (b - a) * i as f64 / n as f64);
        }
    };
    // Cranium: equal steps of the superellipse's angle, so rows are evenly spaced along the
    // surface from the crown down (equal steps in y crowd the sides and leave a cone on top).
    let (y_w, n) = (PROFILE[0].0, 2.4);
    let s_of = |th: f64| th.sin().powf(2.0 / n);
    let th_end = ((0.062 - y_w) / (CROWN_Y - y_w)).powf(n / 2.0).asin();
    let th_top = 1.40;
    for i in 0..9 {
        let th = th_top + (th_end - th_top) * i as f64 / 9.0;
        ys.push(y_w + (CROWN_Y - y_w) * s_of(th));
    }
    seg(&mut ys, 0.062, -0.086, 41);
    seg(&mut ys, -0.086, -0.172, 12);
    ys.push(-0.172);
    // Put one row exactly on the mouth line.
    let m = ys
        .iter()
        .enumerate()
        .min_by(|a, b| (a.1 - MOUTH_Y).abs().total_cmp(&(b.1 - MOUTH_Y).abs()))
        .map(|(i, _)| i)
        .unwrap();
    ys[m] = MOUTH_Y;
    ys
}

/// Azimuth of column `j`: denser over the face (φ = 0 looks along +z, in the middle column;
/// the seam is at the back).
pub(super) fn column_angle(j: usize) -> f64 {
    let s = j as f64 / N_COLS as f64;
    2.0 * PI * s + 0.55 * (2.0 * PI * s).sin() - PI
}

/// Offset of the face surface along its outward normal: nose, brows, sockets, lips, chin,
/// cheeks and ears.
pub(super) fn relief(x: f64, y: f64, front: f64, side: f64) -> f64 {
    let ax = x.abs();
    // Nose: a ridge from the brows to the tip, widening at the nostrils.
    let ridge = smoothstep(0.034, -0.010, y) * (1.0 - smoothstep(-0.012, -0.022, y));
    let nose_w = 0.006 + 0.010 * smoothstep(0.02, -0.012, y);
    let nose = 0.026 * ridge * gauss(x, nose_w);
    let brows = 0.005 * gauss(y - 0.048, 0.006) * (1.0 - smoothstep(0.045, 0.065, ax));
    let sockets = -0.011 * gauss(ax - EYE_X, 0.013) * gauss(y - EYE_Y, 0.009);
    let lip_w = 1.0 - smoothstep(0.012, MOUTH_HALF_WIDTH + 0.003, ax);
    // Upper and lower lip: rounded volumes that meet at the slit, the lower one fuller.
    let lips = lip_w
        * (0.0065 * gauss(y - (MOUTH_Y + 0.0045), 0.0036)
            + 0.0075 * gauss(y - (MOUTH_Y - 0.0065), 0.0042)
            - 0.0012 * gauss(y - MOUTH_Y, 0.0011));
    let philtrum = -0.0015 * gauss(x, 0.004) * gauss(y - (MOUTH_Y + 0.014), 0.004);
    let chin = 0.004 * gauss(x, 0.014) * gauss(y + 0.070, 0.008);
    let cheeks = 0.004 * gauss(ax - 0.045, 0.014) * gauss(y + 0.012, 0.014);
    let ears = 0.009 * gauss(side, 0.2) * gauss(y - 0.006, 0.015);
    front * (nose + brows + sockets + lips + philtrum + chin + cheeks) + ears
}
