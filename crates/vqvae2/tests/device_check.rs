//! `device_check`: flex against itself agrees exactly on every path, and the comparison fails
//! on what a wrong device would give (a difference beyond the tolerance, NaN, a missing value,
//! codes that disagree).

use vqvae2::device_check::{
    self, CODE_AGREEMENT, CheckConfig, Comparison, REL_TOL, agreement, compare,
};
use vqvae2::{Backend, Preset};

#[test]
fn flex_against_itself_agrees_exactly_on_every_path() {
    let _seed = testkit::seeded();
    let config = CheckConfig {
        preset: Preset::Tiny,
        rounds: 1,
        seed: 7,
    };
    let report = device_check::run(Backend::Flex, config).unwrap();
    assert_eq!(report.items.len(), 3);
    for item in &report.items {
        assert_eq!(item.comparison.max_abs_diff, 0.0, "{}", item.name);
        assert!(
            item.comparison.scale > 0.1,
            "{}: output all but zero",
            item.name
        );
        assert!(item.ms_cpu > 0.0 && item.ms_device > 0.0);
    }
    assert_eq!(report.items[0].comparison.codes_agreeing, Some(1.0));
    assert!(report.passed());
    assert_eq!(report.adapter.as_deref(), Some("flex (CPU)"));
    let text = report.to_string();
    assert!(text.ends_with("passed"), "{text}");
}

#[test]
fn a_difference_beyond_the_tolerance_fails() {
    let reference = [0.5f32, -2.0, 1.0];
    // Relative to max(1, 2.0): up to 2e-3 passes.
    let within = [0.5 + 0.9 * 2.0 * REL_TOL, -2.0, 1.0];
    let beyond = [0.5 + 1.1 * 2.0 * REL_TOL, -2.0, 1.0];
    assert!(compare(&within, &reference).passed());
    let c = compare(&beyond, &reference);
    assert!(!c.passed());
    assert!((c.max_abs_diff - 1.1 * 2.0 * REL_TOL).abs() < 1e-6);
    assert_eq!(c.scale, 2.0);
    // Small outputs are held to an absolute 1e-3.
    assert!(!compare(&[2e-3], &[0.0]).passed());
    assert!(compare(&[0.5e-3], &[0.0]).passed());
}

#[test]
fn nan_a_missing_value_or_disagreeing_codes_fail() {
    assert!(!compare(&[f32::NAN, 1.0], &[0.0, 1.0]).passed());
    assert!(!compare(&[0.0, 1.0], &[f32::NAN, 1.0]).passed());
    assert!(!compare(&[0.0], &[0.0, 1.0]).passed());
    let codes: Vec<i64> = (0..100).collect();
    let mut two_off = codes.clone();
    two_off[3] = 99;
    two_off[50] = 0;
    assert_eq!(agreement(&two_off, &codes), 0.98);
    assert_eq!(agreement(&codes[..99], &codes), 0.0);
    let with = |a| Comparison {
        max_abs_diff: 0.0,
        scale: 1.0,
        codes_agreeing: Some(a),
    };
    assert!(!with(agreement(&two_off, &codes)).passed());
    assert!(with(CODE_AGREEMENT).passed());
}

#[cfg(not(feature = "wgpu"))]
#[test]
fn a_build_without_wgpu_says_how_to_get_one() {
    let config = CheckConfig {
        preset: Preset::Tiny,
        rounds: 1,
        seed: 7,
    };
    let err = device_check::run(Backend::Wgpu, config).unwrap_err();
    assert!(err.contains("--features vqvae2/wgpu"), "{err}");
}
