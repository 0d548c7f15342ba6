//! The synthetic head's expression blendshapes: what one unit of each component moves.

use super::*;

/// Displacement of one vertex under one unit of expression component `e`.
pub(super) fn expression_displacement(
    e: usize,
    p: [f64; 3],
    t: Tag,
    bumps: &[([f64; 2], [f64; 3], f64, f64)],
) -> [f64; 3] {
    let (x, y, z) = (p[0], p[1], p[2]);
    let ax = x.abs();
    let front = smoothstep(0.02, 0.06, z);
    let mouth = front * (1.0 - smoothstep(0.02, 0.04, ax)) * gauss(y - MOUTH_Y, 0.014);
    let cavity = if t.cavity > 0 { 1.0 } else { 0.0 };
    let lip_sign = match t.lip_side {
        1 => 1.0,
        -1 => -1.0,
        _ if t.cavity == 1 => 1.0,
        _ if t.cavity == 2 => -1.0,
        _ => {
            if y > MOUTH_Y {
                1.0
            } else {
                -1.0
            }
        }
    };
    let corner =
        |sx: f64| front * gauss(x - sx * MOUTH_HALF_WIDTH, 0.008) * gauss(y - MOUTH_Y, 0.008);
    let corners = corner(1.0) + corner(-1.0);
    let eye_lid = |sx: f64| {
        if t.eye > 0 {
            return 0.0;
        }
        front * gauss(x - sx * EYE_X, 0.011) * gauss(y - (EYE_Y + 0.006), 0.006)
    };
    let brow = front * gauss(y - 0.048, 0.014) * (1.0 - smoothstep(0.045, 0.07, ax));
    let cheek = front * gauss(ax - 0.042, 0.013) * gauss(y + 0.015, 0.012);
    match e {
        0 => {
            let m = (mouth + cavity * 0.8) * if lip_sign > 0.0 { 0.002 } else { -0.006 };
            [0.0, m, 0.0]
        }
        1 => [
            0.006 * x.signum() * corners,
            0.005 * corners + 0.002 * cheek,
            -0.002 * corners,
        ],
        2 => [-0.25 * x * mouth, 0.0, 0.007 * mouth],
        3 => [0.0, -0.0025 * lip_sign * mouth, -0.0015 * mouth],
        4 => [0.0, -0.005 * corners, 0.0],
        // Along the forehead (which leans back as it rises), so the skin slides, not folds.
        5 => [0.0, 0.005 * brow, -0.0015 * brow],
        6 => {
            let inner = brow * (1.0 - smoothstep(0.0, 0.035, ax));
            // tanh, not signum: the two brows draw together without a fold at x = 0.
            [-0.003 * (x / 0.02).tanh() * inner, -0.003 * inner, 0.0]
        }
        7 => [0.0, -0.007 * eye_lid(1.0), 0.0015 * eye_lid(1.0)],
        8 => [0.0, -0.007 * eye_lid(-1.0), 0.0015 * eye_lid(-1.0)],
        9 => [0.0, 0.004 * cheek, 0.002 * cheek],
        10 => {
            let n = front * gauss(ax - 0.012, 0.008) * gauss(y - 0.004, 0.009);
            [0.0, 0.003 * n, 0.0]
        }
        11 => {
            let u = if lip_sign > 0.0 { mouth } else { 0.0 };
            [0.0, 0.003 * u, 0.001 * u]
        }
        _ => {
            let mut d = [0.0; 3];
            for (c, dir, s, amp) in bumps {
                let g = amp * front * gauss(x - c[0], *s) * gauss(y - c[1], *s);
                for k in 0..3 {
                    d[k] += g * dir[k];
                }
            }
            d
        }
    }
}
