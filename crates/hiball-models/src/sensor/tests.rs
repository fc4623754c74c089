//! Tests of the measurement chain: the LEPD relation, the noise statistics against the host's
//! predicted variance (chi-square), dark-light-dark, saturation, AGC, timing and parameters.

use super::*;
use crate::measurement::Outcome;
use proptest::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

const MM: f64 = 1e-3;

fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

fn drive(n: u32) -> LedDrive {
    LedDrive {
        current_a: 2.0,
        integrations: n,
    }
}

/// Chi-square quantile by Wilson–Hilferty (accurate to ~1e-4 relative for dof in the thousands).
fn chi2_quantile(dof: f64, z: f64) -> f64 {
    let a = 2.0 / (9.0 * dof);
    dof * (1.0 - a + z * a.sqrt()).powi(3)
}
/// Standard normal quantiles at 0.1 % and 99.9 %.
const Z_999: f64 = 3.090_232;

/// Statistics of `n` simulated readings of `spots`: per axis the sum of squared normalised
/// errors, the mean error, the mean predicted variance and the empirical variance.
struct Stats {
    n: usize,
    seen: usize,
    sum_z2: [f64; 2],
    mean_err: [f64; 2],
    mean_pred_var: [f64; 2],
    emp_var: [f64; 2],
}

fn run_stats(
    p: &SensorParams,
    spots: &[Spot],
    background_a: f64,
    n_int: u32,
    count: usize,
    seed: u64,
) -> Stats {
    let truth = lepd::true_centroid_m(p, spots).expect("a spot on the area");
    let mut r = rng(seed);
    let mut sum_z2 = [0.0; 2];
    let mut sum_e = [0.0; 2];
    let mut sum_e2 = [0.0; 2];
    let mut sum_v = [0.0; 2];
    let mut seen = 0;
    for _ in 0..count {
        let raw = simulate_reading(p, spots, background_a, &drive(n_int), &mut r);
        if let (_, Outcome::Seen { uv_m, var_uv_m2 }) = interpret(p, &raw) {
            seen += 1;
            for k in 0..2 {
                let e = uv_m[k] - truth[k];
                sum_z2[k] += e * e / var_uv_m2[k];
                sum_e[k] += e;
                sum_e2[k] += e * e;
                sum_v[k] += var_uv_m2[k];
            }
        }
    }
    let s = seen as f64;
    let mean_err = [sum_e[0] / s, sum_e[1] / s];
    Stats {
        n: count,
        seen,
        sum_z2,
        mean_err,
        mean_pred_var: [sum_v[0] / s, sum_v[1] / s],
        emp_var: [
            sum_e2[0] / s - mean_err[0].powi(2),
            sum_e2[1] / s - mean_err[1].powi(2),
        ],
    }
}

fn assert_consistent(st: &Stats, label: &str) {
    assert_eq!(st.seen, st.n, "{label}: every reading should be seen");
    let dof = st.seen as f64;
    let (lo, hi) = (chi2_quantile(dof, -Z_999), chi2_quantile(dof, Z_999));
    for k in 0..2 {
        let axis = ["u", "v"][k];
        assert!(
            st.sum_z2[k] > lo && st.sum_z2[k] < hi,
            "{label} {axis}: sum z² = {:.1} outside the chi-square({dof}) 99.8 % band [{lo:.1}, {hi:.1}] \
             (empirical var {:.3e}, predicted {:.3e})",
            st.sum_z2[k],
            st.emp_var[k],
            st.mean_pred_var[k]
        );
        let se = (st.mean_pred_var[k] / dof).sqrt();
        assert!(
            st.mean_err[k].abs() < 4.0 * se,
            "{label} {axis}: mean error {:.3e} m is more than 4 standard errors ({se:.3e})",
            st.mean_err[k]
        );
    }
}

// ------------------------------------------------------------------------------------ LEPD

#[test]
fn electronics_gain_is_16000_counts_per_microampere() {
    let ev = Electronics::new(&SensorParams::default());
    assert!((ev.counts_per_a * 1e-6 - 16_000.0).abs() < 1e-9);
    assert_eq!(ev.full_scale_counts, 65_535.0);
    // Per-sample circulating Johnson noise about 1 count² at the defaults (100 kΩ, 25 kHz).
    assert!(
        (ev.sheet_johnson_var - 1.06).abs() < 0.01,
        "{}",
        ev.sheet_johnson_var
    );
}

#[test]
fn photocurrent_is_responsivity_times_power() {
    let p = SensorParams::default();
    assert!((p.photocurrent_a(1e-6) - 0.55e-6).abs() < 1e-18);
    assert_eq!(p.photocurrent_a(-1.0), 0.0);
    assert_eq!(p.photocurrent_a(f64::NAN), 0.0);
}

#[test]
fn duo_lateral_channel_currents() {
    let p = SensorParams::default();
    let spot = Spot {
        uv_m: [1.0 * MM, -0.5 * MM],
        current_a: 1e-6,
    };
    let c = lepd::channel_currents_a(&p, &[spot], 0.2e-6);
    // I/2 (1 ± 2u/a) with a = 4 mm: u = 1 mm → 0.75 / 0.25; v = −0.5 mm → 0.375 / 0.625.
    let expect = [
        0.75e-6 + 0.1e-6,
        0.25e-6 + 0.1e-6,
        0.375e-6 + 0.1e-6,
        0.625e-6 + 0.1e-6,
    ];
    for k in 0..4 {
        assert!(
            (c[k] - expect[k]).abs() < 1e-15,
            "channel {k}: {} vs {}",
            c[k],
            expect[k]
        );
    }
    // Two spots: the centroid is the current-weighted mean; a spot off the area counts nothing.
    let a = Spot {
        uv_m: [1.0 * MM, 1.0 * MM],
        current_a: 3e-7,
    };
    let b = Spot {
        uv_m: [-MM, 0.0],
        current_a: 1e-7,
    };
    let off = Spot {
        uv_m: [2.5 * MM, 0.0],
        current_a: 1e-6,
    };
    let centroid = lepd::true_centroid_m(&p, &[a, b, off]).unwrap();
    assert!((centroid[0] - 0.5 * MM).abs() < 1e-15);
    assert!((centroid[1] - 0.75 * MM).abs() < 1e-15);
    assert!(lepd::true_centroid_m(&p, &[off]).is_none());
}

// ------------------------------------------------------------------------------------ noise

#[test]
fn same_seed_same_reading_different_seed_different() {
    let p = SensorParams::default();
    let spots = [Spot {
        uv_m: [0.3 * MM, -1.1 * MM],
        current_a: 2e-7,
    }];
    let a: Vec<RawSample> = {
        let mut r = rng(7);
        (0..50)
            .map(|_| simulate_reading(&p, &spots, 5e-8, &drive(4), &mut r))
            .collect()
    };
    let b: Vec<RawSample> = {
        let mut r = rng(7);
        (0..50)
            .map(|_| simulate_reading(&p, &spots, 5e-8, &drive(4), &mut r))
            .collect()
    };
    let c: Vec<RawSample> = {
        let mut r = rng(8);
        (0..50)
            .map(|_| simulate_reading(&p, &spots, 5e-8, &drive(4), &mut r))
            .collect()
    };
    assert_eq!(a, b);
    assert_ne!(a, c);
    assert!(a.iter().all(|s| s.integrations == 4));
}

#[test]
fn predicted_variance_matches_simulation_chi_square() {
    let p = SensorParams::default();
    let bg = p.typical_background_a;
    // (photocurrent A, integrations): dim far LED, typical 2.5 m LED, bright LED at 1 m.
    let levels = [(2e-8, 8), (2e-7, 4), (1.25e-6, 1)];
    let positions = [[0.0, 0.0], [1.2 * MM, -0.8 * MM], [-1.8 * MM, 1.5 * MM]];
    let mut seed = 100;
    for &(current_a, n) in &levels {
        for uv in positions {
            seed += 1;
            let spots = [Spot {
                uv_m: uv,
                current_a,
            }];
            let st = run_stats(&p, &spots, bg, n, 20_000, seed);
            let label = format!("I = {current_a:.2e} A, n = {n}, uv = {uv:?}");
            assert_consistent(&st, &label);
            // The mean predicted variance itself within 4 % of the empirical one.
            for k in 0..2 {
                let ratio = st.emp_var[k] / st.mean_pred_var[k];
                assert!(
                    (ratio - 1.0).abs() < 0.04,
                    "{label}: empirical/predicted variance {ratio:.4}"
                );
            }
        }
    }
}

#[test]
fn two_spots_centroid_statistics() {
    // One LED through two lenses onto one LEPD: the reading is the current-weighted centroid.
    let p = SensorParams::default();
    let spots = [
        Spot {
            uv_m: [1.5 * MM, 0.5 * MM],
            current_a: 1.5e-7,
        },
        Spot {
            uv_m: [-0.5 * MM, -1.5 * MM],
            current_a: 0.5e-7,
        },
    ];
    let st = run_stats(&p, &spots, 1e-7, 4, 20_000, 9);
    assert_consistent(&st, "two spots");
}

#[test]
fn chi_square_detects_a_wrong_model() {
    // The test must be able to fail: interpret with parameters whose noise is understated
    // (sheet resistance 4× higher, so its Johnson noise 4× lower, and half the flicker residual)
    // against the true simulation.
    let truth = SensorParams::default();
    let wrong = SensorParams {
        interelectrode_resistance_ohm: 4e5,
        phase_noise_sigma_counts: 0.5 * truth.phase_noise_sigma_counts,
        ..SensorParams::default()
    };
    let spots = [Spot {
        uv_m: [0.5 * MM, 0.5 * MM],
        current_a: 2e-7,
    }];
    let mut r = rng(3);
    let mut sum_z2 = 0.0;
    let count = 5_000;
    for _ in 0..count {
        let raw = simulate_reading(&truth, &spots, 5e-8, &drive(4), &mut r);
        if let (_, Outcome::Seen { uv_m, var_uv_m2 }) = interpret(&wrong, &raw) {
            sum_z2 += (uv_m[0] - 0.5 * MM).powi(2) / var_uv_m2[0];
        }
    }
    assert!(
        sum_z2 > chi2_quantile(count as f64, Z_999),
        "sum z² {sum_z2} should exceed the band"
    );
}

#[test]
fn zero_signal_is_not_seen() {
    let p = SensorParams::default();
    let mut r = rng(11);
    for _ in 0..5_000 {
        let raw = simulate_reading(&p, &[], 2e-7, &drive(4), &mut r);
        let (strength, outcome) = interpret(&p, &raw);
        assert_eq!(outcome, Outcome::NotSeen);
        // Strength sums four channels, each carrying the flicker residual (1.5 σ²) and about one
        // count² of other noise per integration: 6 σ of that.
        let sigma = (4.0 * (1.5 * p.phase_noise_sigma_counts.powi(2) + 1.5)).sqrt();
        assert!(strength.abs() < 6.0 * sigma + 5.0, "dark strength {strength} (σ ≈ {sigma:.1})");
    }
    // A spot off the active area is not seen either, and neither is an empty reading.
    let off = [Spot {
        uv_m: [3.0 * MM, 0.0],
        current_a: 1e-6,
    }];
    let raw = simulate_reading(&p, &off, 0.0, &drive(4), &mut r);
    assert_eq!(interpret(&p, &raw).1, Outcome::NotSeen);
    let empty = simulate_reading(&p, &off, 0.0, &drive(0), &mut r);
    assert_eq!(empty, RawSample::default());
    assert_eq!(interpret(&p, &empty), (0.0, Outcome::NotSeen));
}

#[test]
fn detection_threshold_separates_weak_from_strong() {
    // At the defaults σ(x+ − x−) ≈ 9 counts for one integration (the flicker residual, 5 counts
    // per channel and phase, dominates), so 5σ needs ≈ 45 counts of axis sum, ≈ 3 nA. Far
    // below: never seen; far above: always seen.
    let p = SensorParams::default();
    let mut r = rng(12);
    let weak = [Spot {
        uv_m: [0.0, 0.0],
        current_a: 0.1e-9,
    }];
    let strong = [Spot {
        uv_m: [0.0, 0.0],
        current_a: 3e-8,
    }];
    let weak_seen = (0..2_000)
        .filter(|_| {
            matches!(
                interpret(&p, &simulate_reading(&p, &weak, 5e-8, &drive(1), &mut r)).1,
                Outcome::Seen { .. }
            )
        })
        .count();
    let strong_seen = (0..2_000)
        .filter(|_| {
            matches!(
                interpret(&p, &simulate_reading(&p, &strong, 5e-8, &drive(1), &mut r)).1,
                Outcome::Seen { .. }
            )
        })
        .count();
    assert_eq!(weak_seen, 0);
    assert_eq!(strong_seen, 2_000);
}

#[test]
fn overdriven_reading_is_saturated_and_clipped() {
    let p = SensorParams::default();
    let mut r = rng(13);
    // 10 µA at the x+ edge: 160,000 counts per sample wanted on x+, far beyond 65,535.
    let spots = [Spot {
        uv_m: [2.0 * MM, 0.0],
        current_a: 10e-6,
    }];
    let raw = simulate_reading(&p, &spots, 5e-8, &drive(4), &mut r);
    assert_eq!(
        raw.light[0],
        4 * 65_535,
        "every light sample clipped at full scale"
    );
    assert_eq!(interpret(&p, &raw).1, Outcome::Saturated);
    // Just at the limit: about half the samples clip; still saturated.
    let g = Electronics::new(&p).counts_per_a;
    let edge_a = (65_535.0 - p.amp_offset_counts - 0.5 * g * (5e-8 + p.dark_current_a)) / g;
    let spots = [Spot {
        uv_m: [2.0 * MM, 0.0],
        current_a: edge_a,
    }];
    let raw = simulate_reading(&p, &spots, 5e-8, &drive(8), &mut r);
    assert!(raw.light[0] <= 8 * 65_535);
    assert_eq!(interpret(&p, &raw).1, Outcome::Saturated);
    // At the AGC target it is far from saturation.
    let spots = [Spot {
        uv_m: [2.0 * MM, 0.0],
        current_a: 1.25e-6,
    }];
    let raw = simulate_reading(&p, &spots, 5e-8, &drive(8), &mut r);
    assert!(matches!(interpret(&p, &raw).1, Outcome::Seen { .. }));
}

#[test]
fn dark_light_dark_removes_bias_drift_and_background() {
    // A large DC bias, a large per-reading offset, a fast drift and strong background light.
    let p = SensorParams {
        amp_offset_counts: 20_000.0,
        offset_lf_sigma_counts: 500.0,
        offset_drift_sigma_counts_per_s: 1e6,
        ..SensorParams::default()
    };
    let background_a = 1e-6;
    let truth = [0.7 * MM, -1.3 * MM];
    let spots = [Spot {
        uv_m: truth,
        current_a: 3e-7,
    }];
    // With dark-light-dark: unbiased and consistent with the predicted variance.
    let st = run_stats(&p, &spots, background_a, 4, 20_000, 21);
    assert_consistent(&st, "dark-light-dark");
    // Without (light minus the nominal bias only): the background and offsets bias the
    // centroid towards the centre by far more than its noise.
    let mut r = rng(21);
    let count = 2_000;
    let mut mean_err = [0.0; 2];
    for _ in 0..count {
        let raw = simulate_reading(&p, &spots, background_a, &drive(4), &mut r);
        let n = raw.integrations as f64;
        let net: Vec<f64> = raw
            .light
            .iter()
            .map(|&l| l as f64 / n - p.amp_offset_counts)
            .collect();
        for k in 0..2 {
            let (a, b) = (net[2 * k], net[2 * k + 1]);
            mean_err[k] += (0.5 * p.active_side_m * (a - b) / (a + b) - truth[k]) / count as f64;
        }
    }
    let sigma = st.mean_pred_var[0].sqrt();
    assert!(
        mean_err[0].abs() > 20.0 * sigma,
        "no-DLD bias {:.3e} vs σ {sigma:.3e}",
        mean_err[0]
    );
    assert!(
        mean_err[1].abs() > 20.0 * sigma,
        "no-DLD bias {:.3e}",
        mean_err[1]
    );
}

#[test]
fn per_sample_and_summed_simulation_agree() {
    // The summed draw (one normal per phase, rounding errors folded in) against the exact
    // sample-by-sample simulation, at a per-sample σ near the summed path's 0.7-count limit
    // where quantisation matters most: mean and variance of the accumulated counts of each
    // channel and phase, and of the centroid, must agree.
    let p = SensorParams {
        interelectrode_resistance_ohm: 2.2e5,
        ..SensorParams::default()
    };
    let ev = Electronics::new(&p);
    let dark_sd = (ev.circulating_var
        + ev.independent_var
        + ev.shot_var_per_count * 0.5 * ev.counts_per_a * (2e-8 + p.dark_current_a))
        .sqrt();
    assert!(dark_sd > 0.7 && dark_sd < 0.9, "σ {dark_sd}");
    let spots = [Spot {
        uv_m: [0.4 * MM, -MM],
        current_a: 1e-8,
    }];
    let count = 20_000;
    let collect = |force: bool, seed: u64| {
        let mut r = rng(seed);
        let mut s = [0.0f64; 12];
        let mut s2 = [0.0f64; 12];
        for _ in 0..count {
            let raw = noise::simulate_reading_with(&p, &spots, 2e-8, &drive(6), force, &mut r);
            let all = [raw.dark_before, raw.light, raw.dark_after].concat();
            for k in 0..12 {
                let x = all[k] as f64 - 6.0 * p.amp_offset_counts;
                s[k] += x;
                s2[k] += x * x;
            }
        }
        let m: Vec<f64> = s.iter().map(|v| v / count as f64).collect();
        let v: Vec<f64> = (0..12)
            .map(|k| s2[k] / count as f64 - m[k] * m[k])
            .collect();
        (m, v)
    };
    let (m_fast, v_fast) = collect(false, 31);
    let (m_slow, v_slow) = collect(true, 32);
    for k in 0..12 {
        let se = ((v_fast[k] + v_slow[k]) / count as f64).sqrt();
        assert!(
            (m_fast[k] - m_slow[k]).abs() < 4.5 * se,
            "count {k}: means {} vs {}",
            m_fast[k],
            m_slow[k]
        );
        // Two variances from 20,000 samples each: the ratio's σ is 1 %; allow 4.5σ.
        assert!(
            (v_fast[k] / v_slow[k] - 1.0).abs() < 0.045,
            "count {k}: variances {} vs {}",
            v_fast[k],
            v_slow[k]
        );
    }
}

#[test]
fn noise_budget_matches_interpreted_variance() {
    let p = SensorParams::default();
    let spots = [Spot {
        uv_m: [0.8 * MM, -0.4 * MM],
        current_a: 2e-7,
    }];
    let b = noise_budget(&p, &spots, p.typical_background_a, 7);
    let st = run_stats(&p, &spots, p.typical_background_a, 7, 5_000, 41);
    for k in 0..2 {
        let total = [b.u.total_m2, b.v.total_m2][k];
        assert!(
            (st.mean_pred_var[k] / total - 1.0).abs() < 0.01,
            "{} vs {total}",
            st.mean_pred_var[k]
        );
    }
    let parts = b.u;
    let sum = parts.shot_signal_m2
        + parts.shot_background_m2
        + parts.sheet_johnson_m2
        + parts.amp_voltage_m2
        + parts.feedback_johnson_m2
        + parts.quantisation_m2
        + parts.flicker_residual_m2;
    assert!((sum - parts.total_m2).abs() < 1e-12 * parts.total_m2);
    assert!((b.strength - 2.0 * 2e-7 * 1.6e10).abs() < 1e-6);
}

// ------------------------------------------------------------------------------------ AGC

/// A simulated LED seen at `distance_m` whose true strength factor is `factor`, read through
/// the full chain (simulate + interpret) with the spot at `uv`.
fn read_led(
    p: &SensorParams,
    factor: f64,
    distance_m: f64,
    uv: [f64; 2],
    d: &LedDrive,
    r: &mut ChaCha8Rng,
) -> (f64, Outcome) {
    let g = Electronics::new(p).counts_per_a;
    let strength = factor * d.current_a / (distance_m * distance_m);
    let spots = [Spot {
        uv_m: uv,
        current_a: strength / (2.0 * g),
    }];
    interpret(
        p,
        &simulate_reading(p, &spots, p.typical_background_a, d, r),
    )
}

fn agc_step(
    agc: &mut Agc,
    factor: f64,
    distance_m: f64,
    uv: [f64; 2],
    r: &mut ChaCha8Rng,
) -> (LedDrive, Outcome) {
    let p = agc.params().clone();
    let d = agc.drive_for(0, distance_m);
    let (s, outcome) = read_led(&p, factor, distance_m, uv, &d, r);
    agc.update(0, distance_m, &d, s, outcome == Outcome::Saturated);
    (d, outcome)
}

#[test]
fn agc_converges_from_too_high_and_too_low() {
    let p = SensorParams::default();
    let true_factor = 20_000.0;
    for (start, label) in [(4e5, "drive too low"), (1e3, "drive too high")] {
        for distance in [0.8, 2.5] {
            let mut agc = Agc::new(1, &p);
            assert!(agc.set_factor(0, start));
            let mut r = rng(51);
            for _ in 0..80 {
                agc_step(
                    &mut agc,
                    true_factor,
                    distance,
                    [0.5 * MM, 0.2 * MM],
                    &mut r,
                );
            }
            let f = agc.factor(0).unwrap();
            assert!(
                (f / true_factor - 1.0).abs() < 0.02,
                "{label} at {distance} m: factor {f}"
            );
            // The drive now gives the target: current below the limit at 0.8 m, at it at 2.5 m.
            let d = agc.drive_for(0, distance);
            let expected = true_factor * d.current_a / (distance * distance);
            if d.current_a < p.led_max_current_a {
                assert!(
                    (expected / p.agc_target_strength - 1.0).abs() < 0.03,
                    "{label}: {expected}"
                );
            } else {
                let n_needed = (p.agc_target_strength / expected).ceil() as u32;
                assert_eq!(d.integrations, n_needed.min(p.max_integrations));
            }
        }
    }
}

#[test]
fn agc_never_saturates_twice_in_a_row_from_a_stable_state() {
    let p = SensorParams::default();
    let mut r = rng(61);
    let mut saturated_once = 0;
    for trial in 0..300 {
        let distance = 0.6 + 0.01 * (trial % 150) as f64;
        let mut agc = Agc::new(1, &p);
        agc.set_factor(0, 20_000.0);
        for _ in 0..5 {
            agc_step(&mut agc, 20_000.0, distance, [0.0, 0.0], &mut r);
        }
        // Suddenly 1× to 20× brighter, the spot anywhere on the LEPD (worst at an edge).
        let brighter = 1.0 + 19.0 * (trial as f64 / 299.0);
        let uv = [
            if trial % 2 == 0 { 1.95 * MM } else { -MM },
            1.9 * MM * ((trial % 7) as f64 / 6.0 - 0.5),
        ];
        let (_, first) = agc_step(&mut agc, 20_000.0 * brighter, distance, uv, &mut r);
        let (_, second) = agc_step(&mut agc, 20_000.0 * brighter, distance, uv, &mut r);
        if first == Outcome::Saturated {
            saturated_once += 1;
            assert_ne!(
                second,
                Outcome::Saturated,
                "saturated twice at {brighter:.1}× brighter, {distance} m"
            );
        }
    }
    assert!(
        saturated_once > 50,
        "the test should provoke saturations ({saturated_once})"
    );
}

#[test]
fn agc_sudden_brighter_reading_cuts_drive_at_once_and_recovers_slowly() {
    let p = SensorParams::default();
    let mut agc = Agc::new(2, &p);
    agc.set_factor(0, 20_000.0);
    let distance = 1.0;
    let before = agc.drive_for(0, distance);
    assert!(before.current_a < p.led_max_current_a && before.current_a > 0.5);
    let expected = 20_000.0 * before.current_a / (distance * distance);
    // A reading 10× stronger than expected: next drive at most 1/4 of the current.
    agc.update(0, distance, &before, 10.0 * expected, false);
    let after = agc.drive_for(0, distance);
    assert!(
        after.current_a < 0.25 * before.current_a,
        "{} → {}",
        before.current_a,
        after.current_a
    );
    // A saturated reading: at least the saturation step lower.
    let mut agc2 = Agc::new(1, &p);
    agc2.set_factor(0, 20_000.0);
    agc2.update(0, distance, &before, 0.0, true);
    let sat = agc2.drive_for(0, distance);
    assert!(sat.current_a <= before.current_a / p.agc_saturation_step * (1.0 + 1e-12));
    // A reading 10× weaker: the drive rises by no more than 10^α_slow.
    let mut agc3 = Agc::new(1, &p);
    agc3.set_factor(0, 20_000.0);
    agc3.update(0, distance, &before, 0.1 * expected, false);
    let up = agc3.drive_for(0, distance);
    let rise = up.current_a / before.current_a;
    assert!(
        rise > 1.0 && rise <= 10f64.powf(p.agc_alpha_slow) * (1.0 + 1e-9),
        "rise {rise}"
    );
    // Other LEDs are untouched; an out-of-range LED is ignored and driven as new.
    assert_eq!(agc.factor(1), Some(p.agc_initial_factor));
    agc.update(99, distance, &before, 1e9, false);
    assert_eq!(agc.factor(99), None);
    assert_eq!(
        agc.drive_for(99, 2.0),
        agc::drive_for_factor(&p, p.agc_initial_factor, 2.0)
    );
}

#[test]
fn agc_prefers_current_then_integrations() {
    let p = SensorParams::default();
    // Factor 20,000, target 20,000: 1 A at 1 m, 2 A at 1.41 m, beyond that 2 A and more
    // integrations.
    let d = agc::drive_for_factor(&p, 20_000.0, 0.5);
    assert_eq!(d.integrations, 1);
    assert!((d.current_a - 0.25).abs() < 1e-12);
    let d = agc::drive_for_factor(&p, 20_000.0, 2.5);
    assert_eq!(
        d,
        LedDrive {
            current_a: 2.0,
            integrations: 4
        }
    );
    let d = agc::drive_for_factor(&p, 20_000.0, 10.0);
    assert_eq!(
        d,
        LedDrive {
            current_a: 2.0,
            integrations: p.max_integrations
        }
    );
    let d = agc::drive_for_factor(&p, 20_000.0, 0.01);
    assert!(
        (d.current_a - 0.01).abs() < 1e-12 && d.integrations == 1,
        "{d:?}"
    );
    let d = agc::drive_for_factor(&p, 1e9, 0.1);
    assert_eq!(d.current_a, p.led_min_current_a);
}

proptest! {
    #[test]
    fn agc_stays_within_limits(
        ops in proptest::collection::vec(
            (0usize..3, -1.0f64..20.0, prop_oneof![Just(f64::NAN), Just(-1e6), Just(0.0), Just(f64::INFINITY), -1e3f64..1e7], any::<bool>()),
            1..60,
        )
    ) {
        let p = SensorParams::default();
        let mut agc = Agc::new(2, &p);
        for (led, distance, strength, saturated) in ops {
            let d = agc.drive_for(led, distance);
            prop_assert!(d.current_a >= p.led_min_current_a && d.current_a <= p.led_max_current_a);
            prop_assert!(d.integrations >= p.min_integrations && d.integrations <= p.max_integrations);
            prop_assert!(led_on_time_s(&p, &d) <= p.led_max_on_time_s);
            agc.update(led, distance, &d, strength, saturated);
            for k in 0..2 {
                let f = agc.factor(k).unwrap();
                prop_assert!(f >= p.agc_factor_min && f <= p.agc_factor_max && f.is_finite());
            }
        }
    }
}

// ------------------------------------------------------------------------------------ timing

#[test]
fn cycle_timing() {
    let p = SensorParams::default();
    let t4 = cycle_duration_s(&p, &drive(4));
    assert!((t4 - 330e-6).abs() < 1e-12, "{t4}");
    assert!((cycle_duration_s(&p, &drive(1)) - 150e-6).abs() < 1e-12);
    // Typical drives (1–4 integrations) allow 3,000–6,700 cycles per second; the slowest > 1,700.
    assert!(1.0 / t4 > 3_000.0);
    assert!(1.0 / cycle_duration_s(&p, &drive(p.max_integrations)) > 1_700.0);
    for n in 0..=p.max_integrations {
        assert!(led_on_time_s(&p, &drive(n)) <= p.led_max_on_time_s);
    }
    assert!((led_on_time_s(&p, &drive(8)) - 170e-6).abs() < 1e-12);
    // The flash's middle lies inside the cycle.
    let mid = timing::flash_middle_offset_s(&p, &drive(4));
    assert!(mid > 0.0 && mid < t4);
}

// ------------------------------------------------------------------------------------ params

#[test]
fn params_toml_round_trip_and_defaults_valid() {
    let p = SensorParams::default();
    p.validate().unwrap();
    let text = p.to_toml_string().unwrap();
    let q = SensorParams::from_toml_str(&text, "round.toml").unwrap();
    assert_eq!(p, q);
    let partial =
        SensorParams::from_toml_str("# comment\nsample_time_s = 1.5e-5\n", "p.toml").unwrap();
    assert_eq!(partial.sample_time_s, 1.5e-5);
    assert_eq!(partial.adc_bits, 16);
}

#[test]
fn params_bad_toml_names_file_line_and_problem() {
    let err = SensorParams::from_toml_str("adc_bits = 16\nsampel_time_s = 2e-5\n", "lab.toml")
        .unwrap_err();
    let msg = err.to_string();
    assert!(msg.starts_with("lab.toml:2:"), "{msg}");
    assert!(msg.contains("sampel_time_s"), "{msg}");

    let err = SensorParams::from_toml_str("\n\nadc_bits = \"sixteen\"\n", "lab.toml").unwrap_err();
    assert!(err.to_string().starts_with("lab.toml:3:"), "{err}");

    let err =
        SensorParams::from_toml_str("adc_bits = 16\n responsivity_a_per_w = -0.5\n", "lab.toml")
            .unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.starts_with("lab.toml:2:") && msg.contains("responsivity_a_per_w"),
        "{msg}"
    );

    // Too many integrations for the LED's 200 µs on-time limit (§4.2).
    let err = SensorParams::from_toml_str("max_integrations = 12\n", "lab.toml").unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.starts_with("lab.toml:1:") && msg.contains("200"),
        "{msg}"
    );

    let err = SensorParams::from_toml_str("x = [\n", "broken.toml").unwrap_err();
    assert!(err.to_string().starts_with("broken.toml:"), "{err}");
}

#[test]
fn params_get_set_by_name() {
    let mut p = SensorParams::default();
    let names = SensorParams::field_names();
    assert!(names.contains(&"interelectrode_resistance_ohm".to_string()));
    assert_eq!(p.get("adc_bits").unwrap(), 16.0);
    p.set("sample_time_s", 1e-5).unwrap();
    assert_eq!(p.sample_time_s, 1e-5);
    p.set("max_integrations", 4.0).unwrap();
    assert_eq!(p.max_integrations, 4);
    assert!(p.set("max_integrations", 4.5).is_err());
    assert!(p.set("sample_time_s", -1.0).is_err());
    assert_eq!(p.sample_time_s, 1e-5, "unchanged after a refused set");
    assert!(p.set("no_such_field", 1.0).is_err());
    assert!(p.get("no_such_field").is_err());
    for name in &names {
        assert!(p.get(name).is_ok(), "{name}");
    }
}
