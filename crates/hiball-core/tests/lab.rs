//! Integration tests of the hardware stand-in (paper §6.2.2): the [`Lab`] behind
//! the [`Hardware`] trait — determinism, what is and is not seen, the LED pulse limits, bad
//! requests, and that the truth shapes the readings without being handed out.

use nalgebra::{Isometry3, Translation3, UnitQuaternion};

use hiball::ball::{CameraModel, HiBall, TrueOptics, ViewId, NUM_VIEWS};
use hiball::ceiling::{Ceiling, LedId};
use hiball::device::{Hardware, MeasureRequest, Measurement, Outcome};
use hiball::motion::Trajectory;
use hiball::sensor::{Agc, LedDrive, SensorParams};
use hiball::sim::{Lab, LabConfig};
use hiball::Error;

/// The ball at head height under the middle of the default ceiling, top lens straight up.
fn head_pose() -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::new(2.7, 1.9, 1.7), UnitQuaternion::identity())
}

/// A path that holds `pose` for a long time (two samples; the lab interpolates between them).
fn still(pose: Isometry3<f64>) -> Trajectory {
    Trajectory::new(vec![0.0, 1.0e6], vec![pose, pose]).unwrap()
}

fn lab_at(pose: Isometry3<f64>, config: LabConfig) -> Lab {
    Lab::new(Ceiling::unc_default(), vec![still(pose)], config).unwrap()
}

fn ideal(seed: u64) -> LabConfig {
    LabConfig { led_error_sigma_m: 0.0, use_unit_optics: false, seed, ..LabConfig::default() }
}

/// The drive the tracker's automatic gain control would start with for LED `led` at `distance_m`.
fn drive(params: &SensorParams, n_leds: usize, led: LedId, distance_m: f64) -> LedDrive {
    Agc::new(n_leds, params).drive_for(led.0 as usize, distance_m)
}

/// Every (view, LED) pair whose *design* LED the ideal optics image onto that view's LEPD within
/// `fraction` of its half-side, for a ball at `pose`, with the predicted ideal `uv`.
fn visible_pairs(ceiling: &Ceiling, pose: &Isometry3<f64>, fraction: f64) -> Vec<(ViewId, LedId, [f64; 2])> {
    let design = HiBall::design();
    let optics = TrueOptics::ideal(&design);
    let mut out = Vec::new();
    for view in (0..NUM_VIEWS as u8).map(ViewId) {
        let half = 0.5 * design.lens_and_lepd(view).1.active_side_m;
        for (i, led) in ceiling.leds().iter().enumerate() {
            let in_ball = pose.inverse_transform_point(&led.position_m);
            if let Some(img) = optics.image(view, &in_ball) {
                if img.uv_m[0].abs() < fraction * half && img.uv_m[1].abs() < fraction * half {
                    out.push((view, LedId(i as u32), img.uv_m));
                }
            }
        }
    }
    out
}

/// Measure every pair once, in order, spacing them so that no LED breaks its duty cycle.
fn measure_all(lab: &mut Lab, pairs: &[(ViewId, LedId, [f64; 2])], pose: &Isometry3<f64>) -> Vec<Measurement> {
    let params = lab.config().sensor.clone();
    let n = lab.ceiling().len();
    let mut out = Vec::new();
    for &(view, led, _) in pairs {
        let d = (lab.ceiling().led(led).position_m - pose.translation.vector).coords.norm();
        let request = MeasureRequest { ball: 0, view, led, drive: drive(&params, n, led, d) };
        out.push(lab.measure(&request).unwrap());
        lab.wait(0.02);
    }
    out
}

fn measurement_bits(m: &Measurement) -> Vec<u64> {
    let mut v = vec![m.t_s.to_bits(), m.duration_s.to_bits(), m.strength.to_bits(), m.raw.integrations as u64];
    v.extend(m.raw.dark_before.iter().chain(m.raw.light.iter()).chain(m.raw.dark_after.iter()).map(|&c| c as u64));
    match m.outcome {
        Outcome::Seen { uv_m, var_uv_m2 } => v.extend(uv_m.iter().chain(var_uv_m2.iter()).map(|x| x.to_bits())),
        Outcome::NotSeen => v.push(1),
        Outcome::Saturated => v.push(2),
    }
    v
}

#[test]
fn same_seed_gives_bit_identical_measurements_and_another_seed_does_not() {
    let pose = head_pose();
    let ceiling = Ceiling::unc_default();
    let pairs = visible_pairs(&ceiling, &pose, 0.8);
    assert!(pairs.len() > 50, "only {} visible pairs", pairs.len());
    let pairs = &pairs[..50];
    let config = LabConfig { seed: 7, ..LabConfig::default() }; // manufactured optics, LED errors
    let a: Vec<Vec<u64>> = measure_all(&mut lab_at(pose, config.clone()), pairs, &pose).iter().map(measurement_bits).collect();
    let b: Vec<Vec<u64>> = measure_all(&mut lab_at(pose, config.clone()), pairs, &pose).iter().map(measurement_bits).collect();
    assert_eq!(a, b, "the same seed must give bit-identical measurements");
    let c: Vec<Vec<u64>> = measure_all(&mut lab_at(pose, LabConfig { seed: 8, ..config }), pairs, &pose).iter().map(measurement_bits).collect();
    let differ = a.iter().zip(&c).filter(|(x, y)| x != y).count();
    assert_eq!(differ, a.len(), "another seed must change every noisy reading ({differ} of {} differ)", a.len());
}

#[test]
fn led_straight_above_the_top_lens_is_seen_near_the_lepd_centre_through_view_0() {
    let ceiling = Ceiling::unc_default();
    let pose0 = head_pose();
    // put the ball right under the LED nearest to the usual head position
    let (i, led) = ceiling
        .leds()
        .iter()
        .enumerate()
        .min_by(|a, b| {
            let da = (a.1.position_m.coords.xy() - pose0.translation.vector.xy()).norm();
            let db = (b.1.position_m.coords.xy() - pose0.translation.vector.xy()).norm();
            da.total_cmp(&db)
        })
        .unwrap();
    let design = HiBall::design();
    let top = CameraModel::pinhole(&design).centre_in_ball(ViewId(0));
    let pose = Isometry3::from_parts(Translation3::new(led.position_m.x - top.x, led.position_m.y - top.y, 1.7), UnitQuaternion::identity());
    let mut lab = lab_at(pose, ideal(3));
    let params = lab.config().sensor.clone();
    let d = led.position_m.z - 1.7;
    let request = MeasureRequest { ball: 0, view: ViewId(0), led: LedId(i as u32), drive: drive(&params, ceiling.len(), LedId(i as u32), d) };
    let m = lab.measure(&request).unwrap();
    let Outcome::Seen { uv_m, var_uv_m2 } = m.outcome else { panic!("{:?}", m.outcome) };
    // an LED on the axis images at the centre; noise is a few µm at this range
    let sigma = var_uv_m2[0].max(var_uv_m2[1]).sqrt();
    assert!(sigma > 0.0 && sigma < 20e-6, "predicted σ {sigma:e} m");
    assert!(uv_m[0].abs() < 6.0 * sigma + 1e-9 && uv_m[1].abs() < 6.0 * sigma + 1e-9, "uv {uv_m:?} m, σ {sigma:e} m");
    assert!(m.strength > 0.0);
    assert!(m.t_s > 0.0 && m.t_s < m.duration_s, "flash middle {} s within the cycle {} s", m.t_s, m.duration_s);
    assert!((lab.now_s() - m.duration_s).abs() < 1e-15, "the clock advances by the cycle");
}

#[test]
fn led_outside_every_view_is_not_seen() {
    let pose = head_pose();
    let ceiling = Ceiling::unc_default();
    let pairs = visible_pairs(&ceiling, &pose, 1.2);
    let design = HiBall::design();
    let optics = TrueOptics::ideal(&design);
    // an LED no view images (checked against every view), and every view read for it
    let (i, led) = ceiling
        .leds()
        .iter()
        .enumerate()
        .find(|(i, l)| {
            let in_ball = pose.inverse_transform_point(&l.position_m);
            !pairs.iter().any(|p| p.1 .0 == *i as u32) && ViewId::all().all(|v| optics.image(v, &in_ball).is_none())
        })
        .expect("some LED is in no view");
    let mut lab = lab_at(pose, ideal(5));
    let params = lab.config().sensor.clone();
    let d = (led.position_m - pose.translation.vector).coords.norm();
    for view in ViewId::all() {
        let request = MeasureRequest { ball: 0, view, led: LedId(i as u32), drive: drive(&params, ceiling.len(), LedId(i as u32), d) };
        let m = lab.measure(&request).unwrap();
        assert_eq!(m.outcome, Outcome::NotSeen, "view {}: LED {i} is in no view", view.0);
        lab.wait(0.02);
    }
}

#[test]
fn reading_a_view_whose_lepd_the_led_does_not_reach_is_not_seen() {
    let pose = head_pose();
    let ceiling = Ceiling::unc_default();
    let design = HiBall::design();
    let pairs = visible_pairs(&ceiling, &pose, 0.5);
    let &(seen_view, led, _) = pairs.iter().find(|p| p.0 == ViewId(0)).expect("view 0 sees an LED");
    let lepd = design.view(seen_view).lepd;
    // a view on another LEPD: its LEPD gets no light from this LED
    let other = ViewId::all().find(|v| design.view(*v).lepd != lepd).unwrap();
    let mut lab = lab_at(pose, ideal(9));
    let params = lab.config().sensor.clone();
    let d = (ceiling.led(led).position_m - pose.translation.vector).coords.norm();
    let dr = drive(&params, ceiling.len(), led, d);
    let m = lab.measure(&MeasureRequest { ball: 0, view: other, led, drive: dr }).unwrap();
    assert_eq!(m.outcome, Outcome::NotSeen, "view {} (LEPD {}) cannot see LED {} imaged on LEPD {lepd}", other.0, design.view(other).lepd, led.0);
    lab.wait(0.02);
    let m = lab.measure(&MeasureRequest { ball: 0, view: seen_view, led, drive: dr }).unwrap();
    assert!(matches!(m.outcome, Outcome::Seen { .. }), "the same LED through its own view is seen: {:?}", m.outcome);
}

#[test]
fn flashing_the_same_led_twice_back_to_back_breaks_the_duty_cycle_and_changes_nothing() {
    let pose = head_pose();
    let ceiling = Ceiling::unc_default();
    let pairs = visible_pairs(&ceiling, &pose, 0.5);
    let (view, led, _) = pairs[0];
    let mut lab = lab_at(pose, ideal(2));
    let params = lab.config().sensor.clone();
    let d = (ceiling.led(led).position_m - pose.translation.vector).coords.norm();
    let request = MeasureRequest { ball: 0, view, led, drive: drive(&params, ceiling.len(), led, d) };
    lab.measure(&request).unwrap();
    let clock = lab.now_s();
    let err = lab.measure(&request).unwrap_err();
    assert!(matches!(err, Error::Limit(_)), "{err}");
    assert_eq!(lab.now_s().to_bits(), clock.to_bits(), "a refused request takes no time");
    // the refused flash was not recorded: after the LED has rested, the same request works, and
    // gives the same reading a lab that was never asked twice gives (same noise stream)
    let mut twin = lab_at(pose, ideal(2));
    twin.measure(&request).unwrap();
    lab.wait(0.01);
    twin.wait(0.01);
    let a = lab.measure(&request).unwrap();
    let b = twin.measure(&request).unwrap();
    assert_eq!(measurement_bits(&a), measurement_bits(&b), "the refused request must not touch the guard, clock or noise stream");
    // too much current is refused as a limit too
    lab.wait(0.01);
    let hot = MeasureRequest { drive: LedDrive { current_a: 2.5, integrations: 1 }, ..request };
    assert!(matches!(lab.measure(&hot), Err(Error::Limit(_))));
}

#[test]
fn bad_requests_are_invalid() {
    let pose = head_pose();
    let mut lab = lab_at(pose, ideal(4));
    let n = lab.ceiling().len() as u32;
    let good = MeasureRequest { ball: 0, view: ViewId(0), led: LedId(0), drive: LedDrive { current_a: 1.0, integrations: 2 } };
    let cases = [
        ("view 26", MeasureRequest { view: ViewId(26), ..good }),
        ("LED out of range", MeasureRequest { led: LedId(n), ..good }),
        ("ball out of range", MeasureRequest { ball: 1, ..good }),
        ("no integrations", MeasureRequest { drive: LedDrive { current_a: 1.0, integrations: 0 }, ..good }),
        ("NaN current", MeasureRequest { drive: LedDrive { current_a: f64::NAN, integrations: 2 }, ..good }),
        ("negative current", MeasureRequest { drive: LedDrive { current_a: -1.0, integrations: 2 }, ..good }),
    ];
    for (what, r) in cases {
        let clock = lab.now_s();
        match lab.measure(&r) {
            Err(Error::Invalid { .. }) => {}
            other => panic!("{what}: expected Error::Invalid, got {other:?}"),
        }
        assert_eq!(lab.now_s().to_bits(), clock.to_bits(), "{what}: a refused request takes no time");
    }
    assert!(lab.measure(&good).is_ok(), "the good request itself is fine");
}

/// A [`Measurement`] carries no truth (there is no field for it: a compile-level property). The
/// truth still shapes the readings: two labs with the same design, seed and request but different
/// true LED errors read different centroids — by about the image of the LED error.
#[test]
fn the_truth_shapes_readings_without_being_handed_out() {
    let pose = head_pose();
    let ceiling = Ceiling::unc_default();
    let pairs = visible_pairs(&ceiling, &pose, 0.5);
    let pairs: Vec<_> = pairs.into_iter().filter(|p| p.0 == ViewId(0)).take(10).collect();
    assert!(!pairs.is_empty());
    let exact = LabConfig { led_error_sigma_m: 0.0, use_unit_optics: false, seed: 21, ..LabConfig::default() };
    let perturbed = LabConfig { led_error_sigma_m: 3e-3, ..exact.clone() };
    let a = measure_all(&mut lab_at(pose, exact), &pairs, &pose);
    let mut lab_b = lab_at(pose, perturbed);
    let b = measure_all(&mut lab_b, &pairs, &pose);
    let design = HiBall::design();
    let optics = TrueOptics::ideal(&design);
    let truth = lab_b.truth();
    for ((ma, mb), &(view, led, _)) in a.iter().zip(&b).zip(&pairs) {
        let (Outcome::Seen { uv_m: ua, var_uv_m2: va }, Outcome::Seen { uv_m: ub, .. }) = (ma.outcome, mb.outcome) else {
            panic!("both labs see LED {}: {:?} {:?}", led.0, ma.outcome, mb.outcome)
        };
        // the timing and the request are the same; the centroid moved with the LED's true error
        assert_eq!(ma.t_s.to_bits(), mb.t_s.to_bits());
        let true_uv = optics.image(view, &pose.inverse_transform_point(&truth.led_positions_m()[led.0 as usize])).unwrap().uv_m;
        let design_uv = optics.image(view, &pose.inverse_transform_point(&ceiling.led(led).position_m)).unwrap().uv_m;
        let shift = ((true_uv[0] - design_uv[0]).powi(2) + (true_uv[1] - design_uv[1]).powi(2)).sqrt();
        let moved = ((ub[0] - ua[0]).powi(2) + (ub[1] - ua[1]).powi(2)).sqrt();
        let sigma = (va[0] + va[1]).sqrt();
        assert!(moved > 0.0);
        assert!((moved - shift).abs() < 8.0 * sigma + 0.05 * shift, "LED {}: reading moved {moved:e} m, its image moved {shift:e} m (σ {sigma:e})", led.0);
    }
}

/// The ideal optics are the design pinholes: the lab images an LED exactly where the runtime
/// design camera model projects it (so a tracker with that model has no model error).
#[test]
fn ideal_optics_image_where_the_design_pinhole_projects() {
    let design = HiBall::design();
    let camera = CameraModel::pinhole(&design);
    let ceiling = Ceiling::unc_default();
    let pose = head_pose();
    let pairs = visible_pairs(&ceiling, &pose, 1.0);
    assert!(pairs.len() > 50);
    for (view, led, uv) in pairs {
        let p = camera.project(view, &pose.inverse_transform_point(&ceiling.led(led).position_m)).unwrap();
        assert!((p[0] - uv[0]).abs() < 1e-12 && (p[1] - uv[1]).abs() < 1e-12, "view {} LED {}: {p:?} vs {uv:?}", view.0, led.0);
    }
}

/// The sensor chain's predicted variance (§6.2.1) is honest against the simulated noise: over many
/// readings of still LEDs the normalised squared error `(u − u_true)²/var_u` averages 1 per axis.
#[test]
fn predicted_measurement_variance_matches_the_simulated_noise() {
    let pose = head_pose();
    let ceiling = Ceiling::unc_default();
    let pairs = visible_pairs(&ceiling, &pose, 0.8);
    let mut lab = lab_at(pose, ideal(31));
    let params = lab.config().sensor.clone();
    let mut sum = [0.0; 2];
    let mut mean = [0.0; 2];
    let mut var_sum = [0.0; 2];
    let mut n = 0usize;
    for round in 0..40 {
        for &(view, led, uv_true) in &pairs {
            let d = (ceiling.led(led).position_m - pose.translation.vector).coords.norm();
            let request = MeasureRequest { ball: 0, view, led, drive: drive(&params, ceiling.len(), led, d) };
            let m = lab.measure(&request).unwrap();
            if let Outcome::Seen { uv_m, var_uv_m2 } = m.outcome {
                for k in 0..2 {
                    let e = uv_m[k] - uv_true[k];
                    sum[k] += e * e / var_uv_m2[k];
                    mean[k] += e / var_uv_m2[k].sqrt();
                    var_sum[k] += var_uv_m2[k];
                }
                n += 1;
            }
        }
        lab.wait(0.01 * (round + 1) as f64);
    }
    let z2 = [sum[0] / n as f64, sum[1] / n as f64];
    let zm = [mean[0] / n as f64, mean[1] / n as f64];
    let sig = [(var_sum[0] / n as f64).sqrt(), (var_sum[1] / n as f64).sqrt()];
    println!("{n} readings: mean normalised squared error u {:.3}, v {:.3}; mean normalised error {:.3?}; RMS predicted σ {:.3e} {:.3e} m", z2[0], z2[1], zm, sig[0], sig[1]);
    let band = 4.0 * (2.0 / n as f64).sqrt();
    for k in 0..2 {
        assert!((z2[k] - 1.0).abs() < band + 0.1, "axis {k}: mean (e²/var) = {:.3} over {n} readings", z2[k]);
        assert!(zm[k].abs() < 4.0 / (n as f64).sqrt() + 0.05, "axis {k}: bias {:.3} σ", zm[k]);
    }
}
