//! The paper's preprocessing of a recorded path (§6.2.2): a noncausal zero-phase low-pass that
//! removes the energy above 2 Hz, and resampling at the simulator's rate (usually 1,000 Hz).
//!
//! ## The filter
//! A digital Butterworth low-pass of order `n` (default [`DEFAULT_ORDER`] = 4), designed by the
//! bilinear transform with pre-warping (so its −3 dB point per pass is exactly `cutoff_hz`) and
//! run as cascaded second-order sections (biquads, transposed direct form II), which stay
//! accurate in `f64` even at 2 Hz / 1,000 Hz where a direct-form polynomial would not.
//!
//! Zero phase comes from running it forward and then backward ("filtfilt", Gustafsson 1996):
//! the phase cancels and the magnitude is squared, `|H_ff(f)| = 1 / (1 + (f/fc)^(2n))`, so the
//! **−6 dB point of the whole filter is `cutoff_hz`**; with `n = 4` a 0.5 Hz component keeps
//! 99.998 % of its amplitude and a 10 Hz one is attenuated by 112 dB.
//!
//! Ends: before filtering, the signal is extended at each end by its point reflection
//! (`2 x[0] − x[k]`, which continues the value *and* the slope, so a moving path has no step
//! there), over [`PAD_PERIODS`] / `cutoff_hz` seconds (3 s at 2 Hz, about 14 time constants of
//! the slowest pole), and each pass starts from the filter's steady state for its first value.
//! The padding is removed afterwards. What is left of the start-up transient is below 1 µm on a
//! 0.8 m/s ramp (checked in a test).
//!
//! ## Orientation
//! The four quaternion components, made sign-continuous first (`q` and `−q` are the same
//! rotation), are filtered as four signals and the result is renormalised. This is correct for
//! large rotations *over the path*: the filter is a short local weighted average (its impulse
//! response is ~0.5 s long at 2 Hz), so it only ever averages quaternions that are close to one
//! another, and the normalised weighted average of nearby unit quaternions is their rotation mean
//! to second order in the spread. A steady spin at rate ω makes the components oscillate at
//! ω / 4π (0.5 Hz for 360°/s), which the filter passes; a uniform loss of amplitude would be
//! undone exactly by the renormalisation.
//!
//! ## Order of operations in [`preprocess`]
//! Drop-outs are handled first ([`super::gaps`]), then the path is resampled onto the uniform
//! output grid (linear position, slerp orientation), then filtered on that grid. Filtering after
//! resampling (the paper's text suggests the opposite order) needs no uniform *input* rate
//! (real recordings jitter: TUM fr2 has intervals from 0.1 ms to 13 ms) and gives a smooth
//! output, whereas linear interpolation of an already filtered 70 Hz path would leave a kink
//! at every input sample; the low-pass removes the kinks of the linear interpolation, whose
//! spectral images lie at multiples of the input rate, far above 2 Hz.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};

use super::gaps::{handle_gaps, GapOptions, GapReport, SplitPolicy};
use super::{interpolate_pose, Trajectory};
use crate::error::{Error, Result};

/// Default Butterworth order per pass. Chosen: 4 gives a flat pass band (< 0.01 % loss below
/// 0.7 Hz) and > 100 dB at 10 Hz after forward–backward filtering, with little ringing (a
/// higher order rings longer for only sharper roll-off, which human motion does not need).
pub const DEFAULT_ORDER: usize = 4;

/// Reflection padding at each end, in periods of the cut-off frequency (`PAD_PERIODS /
/// cutoff_hz` seconds). Chosen: 6 periods ≈ 14 time constants of the slowest pole for order 4
/// (τ = 1 / (2π f_c sin(π/8)) = 0.21 s at 2 Hz), so a start-up mismatch decays by e⁻¹⁴.
pub const PAD_PERIODS: f64 = 6.0;

/// One second-order section `H(z) = (b0 + b1 z⁻¹ + b2 z⁻²) / (1 + a1 z⁻¹ + a2 z⁻²)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Biquad {
    /// Numerator `b0, b1, b2`.
    pub b: [f64; 3],
    /// Denominator `a1, a2` (`a0 = 1`).
    pub a: [f64; 2],
}

/// A digital Butterworth low-pass as cascaded second-order sections, unit gain at DC.
#[derive(Debug, Clone, PartialEq)]
pub struct Butterworth {
    /// The sections, applied in order.
    pub sections: Vec<Biquad>,
    /// Filter order (number of poles).
    pub order: usize,
    /// −3 dB frequency of one pass, Hz.
    pub cutoff_hz: f64,
    /// Sample rate, Hz.
    pub rate_hz: f64,
}

/// Design a Butterworth low-pass of `order` poles, −3 dB at `cutoff_hz` for a signal sampled at
/// `rate_hz`: analogue poles `s_k = ω_a e^{iθ_k}`, `θ_k = π/2 + π(2k+1)/(2n)`, pre-warped
/// `ω_a = 2 f_s tan(π f_c / f_s)`, bilinear transform `z = (2 f_s + s)/(2 f_s − s)`, zeros at
/// `z = −1`, each section scaled to unit gain at DC.
pub fn butterworth_low_pass(order: usize, cutoff_hz: f64, rate_hz: f64) -> Result<Butterworth> {
    if !(1..=16).contains(&order) {
        return Err(Error::invalid("filter order", format!("{order} is not in 1..=16")));
    }
    if !(rate_hz.is_finite() && rate_hz > 0.0) {
        return Err(Error::invalid("rate_hz", format!("{rate_hz} is not a positive rate")));
    }
    if !(cutoff_hz.is_finite() && cutoff_hz > 0.0 && cutoff_hz < 0.5 * rate_hz) {
        return Err(Error::invalid(
            "cutoff_hz",
            format!("{cutoff_hz} Hz must be positive and below the Nyquist frequency {} Hz", 0.5 * rate_hz),
        ));
    }
    let fs2 = 2.0 * rate_hz;
    let wa = fs2 * (std::f64::consts::PI * cutoff_hz / rate_hz).tan();
    let n = order as f64;
    let mut sections = Vec::with_capacity(order.div_ceil(2));
    for k in 0..order / 2 {
        let theta = std::f64::consts::FRAC_PI_2 + std::f64::consts::PI * (2.0 * k as f64 + 1.0) / (2.0 * n);
        let (sr, si) = (wa * theta.cos(), wa * theta.sin());
        // z = (fs2 + s) / (fs2 - s)
        let (nr, ni) = (fs2 + sr, si);
        let (dr, di) = (fs2 - sr, -si);
        let d2 = dr * dr + di * di;
        let zr = (nr * dr + ni * di) / d2;
        let zi = (ni * dr - nr * di) / d2;
        let a1 = -2.0 * zr;
        let a2 = zr * zr + zi * zi;
        let g = (1.0 + a1 + a2) / 4.0;
        sections.push(Biquad { b: [g, 2.0 * g, g], a: [a1, a2] });
    }
    if order % 2 == 1 {
        let zr = (fs2 - wa) / (fs2 + wa);
        let g = (1.0 - zr) / 2.0;
        sections.push(Biquad { b: [g, g, 0.0], a: [-zr, 0.0] });
    }
    Ok(Butterworth { sections, order, cutoff_hz, rate_hz })
}

impl Butterworth {
    /// Magnitude of one (forward) pass at `f_hz`, from the sections' transfer functions.
    pub fn gain_at(&self, f_hz: f64) -> f64 {
        let w = 2.0 * std::f64::consts::PI * f_hz / self.rate_hz;
        let (c1, s1, c2, s2) = (w.cos(), -w.sin(), (2.0 * w).cos(), -(2.0 * w).sin());
        let mut g = 1.0;
        for s in &self.sections {
            let nr = s.b[0] + s.b[1] * c1 + s.b[2] * c2;
            let ni = s.b[1] * s1 + s.b[2] * s2;
            let dr = 1.0 + s.a[0] * c1 + s.a[1] * c2;
            let di = s.a[0] * s1 + s.a[1] * s2;
            g *= ((nr * nr + ni * ni) / (dr * dr + di * di)).sqrt();
        }
        g
    }

    /// One causal pass over `x` in place, each section starting from its steady state for a
    /// constant input `x[0]` (unit DC gain, so every section's steady state uses `x[0]`).
    pub fn filter_in_place(&self, x: &mut [f64]) {
        let Some(&x0) = x.first() else { return };
        let mut state = self.rest_state(x0);
        for v in x.iter_mut() {
            *v = self.step(&mut state, *v);
        }
    }

    /// Every section's state (transposed direct form II) at rest with input = output = `x0`:
    /// where a pass over a signal that begins at `x0` starts ([`Butterworth::filter_in_place`]).
    pub fn rest_state(&self, x0: f64) -> Vec<[f64; 2]> {
        self.sections
            .iter()
            .map(|s| {
                let z2 = (s.b[2] - s.a[1]) * x0;
                [(s.b[1] - s.a[0]) * x0 + z2, z2]
            })
            .collect()
    }

    /// One sample through the cascade: `state` (one entry per section, from
    /// [`Butterworth::rest_state`]) advances, and the output is returned. A pass sample by
    /// sample gives the same numbers as section by section: each section sees the same inputs
    /// in the same order.
    #[inline]
    pub fn step(&self, state: &mut [[f64; 2]], x: f64) -> f64 {
        let mut v = x;
        for (s, z) in self.sections.iter().zip(state.iter_mut()) {
            let [b0, b1, b2] = s.b;
            let [a1, a2] = s.a;
            let y = b0 * v + z[0];
            z[0] = b1 * v - a1 * y + z[1];
            z[1] = b2 * v - a2 * y;
            v = y;
        }
        v
    }

    /// Number of reflection-padding samples used by [`filtfilt`].
    pub fn pad_len(&self) -> usize {
        (PAD_PERIODS / self.cutoff_hz * self.rate_hz).ceil() as usize
    }
}

/// Zero-phase (forward–backward) filtering of a uniformly sampled signal with point-reflection
/// padding at both ends (see the module docs). Returns a signal as long as `x`.
pub fn filtfilt(filter: &Butterworth, x: &[f64]) -> Vec<f64> {
    let n = x.len();
    if n < 2 {
        return x.to_vec();
    }
    let pad = filter.pad_len().min(n - 1);
    let mut buf = Vec::with_capacity(n + 2 * pad);
    let (first, last) = (x[0], x[n - 1]);
    buf.extend((1..=pad).rev().map(|k| 2.0 * first - x[k]));
    buf.extend_from_slice(x);
    buf.extend((1..=pad).map(|k| 2.0 * last - x[n - 1 - k]));
    filter.filter_in_place(&mut buf);
    buf.reverse();
    filter.filter_in_place(&mut buf);
    buf.reverse();
    buf[pad..pad + n].to_vec()
}

/// Resample onto the uniform grid `t_k = t_0 + k / rate_hz`, `k = 0 ..= ⌊duration · rate⌋`:
/// linear in position, slerp (shortest path) in orientation.
pub fn resample(traj: &Trajectory, rate_hz: f64) -> Result<Trajectory> {
    traj.validate("trajectory")?;
    if !(rate_hz.is_finite() && rate_hz > 0.0) {
        return Err(Error::invalid("rate_hz", format!("{rate_hz} is not a positive rate")));
    }
    let t0 = traj.t_s[0];
    // the slack keeps a grid point that lands on the last sample up to rounding
    let steps = (traj.duration_s() * rate_hz + 1e-6).floor();
    if steps > 1e9 {
        return Err(Error::invalid("rate_hz", format!("{steps} samples would be too many")));
    }
    let m = steps as usize + 1;
    let mut out = Trajectory { t_s: Vec::with_capacity(m), poses: Vec::with_capacity(m) };
    let mut i = 0usize; // t_s[i] <= t < t_s[i+1]
    let n = traj.len();
    for k in 0..m {
        let t = t0 + k as f64 / rate_hz;
        while i + 2 < n && traj.t_s[i + 1] <= t {
            i += 1;
        }
        let pose = if n == 1 {
            traj.poses[0]
        } else {
            let (ta, tb) = (traj.t_s[i], traj.t_s[i + 1]);
            let f = ((t - ta) / (tb - ta)).clamp(0.0, 1.0);
            interpolate_pose(&traj.poses[i], &traj.poses[i + 1], f)
        };
        out.t_s.push(t);
        out.poses.push(pose);
    }
    Ok(out)
}

/// Zero-phase low-pass a uniformly sampled trajectory: position components and sign-continuous
/// quaternion components, then renormalise (see the module docs). `rate_hz` is the rate the
/// trajectory is sampled at.
pub fn low_pass_trajectory(traj: &Trajectory, filter: &Butterworth) -> Trajectory {
    let mut src = traj.clone();
    src.make_quaternions_continuous();
    let n = src.len();
    let mut channels: Vec<Vec<f64>> = (0..7).map(|_| Vec::with_capacity(n)).collect();
    for p in &src.poses {
        let v = &p.translation.vector;
        let q = &p.rotation;
        for (c, x) in channels.iter_mut().zip([v.x, v.y, v.z, q.i, q.j, q.k, q.w]) {
            c.push(x);
        }
    }
    let f: Vec<Vec<f64>> = channels.iter().map(|c| filtfilt(filter, c)).collect();
    let poses = (0..n)
        .map(|k| {
            let q = Quaternion::new(f[6][k], f[3][k], f[4][k], f[5][k]);
            let rot = UnitQuaternion::try_new(q, 1e-12).unwrap_or(src.poses[k].rotation);
            Isometry3::from_parts(Translation3::from(Vector3::new(f[0][k], f[1][k], f[2][k])), rot)
        })
        .collect();
    Trajectory { t_s: src.t_s, poses }
}

/// Options of [`preprocess`]; the defaults are the paper's (§6.2.2).
#[derive(Debug, Clone, PartialEq)]
pub struct PreprocessOptions {
    /// Low-pass cut-off, Hz (−3 dB per pass, −6 dB after forward–backward). Default 2 Hz, the
    /// paper's ("eliminate energy above 2 Hz").
    pub cutoff_hz: f64,
    /// Output sample rate, Hz. Default 1,000 Hz, the paper's usual simulator rate.
    pub rate_hz: f64,
    /// Butterworth order per pass. Default [`DEFAULT_ORDER`].
    pub order: usize,
    /// Drop-out handling applied first; a path split at long drop-outs keeps its longest
    /// segment (the report lists every gap and segment).
    pub gaps: GapOptions,
    /// Start the output at t = 0 (recorded paths carry epoch timestamps). Default true.
    pub rebase_time: bool,
}

impl Default for PreprocessOptions {
    fn default() -> Self {
        PreprocessOptions {
            cutoff_hz: 2.0,
            rate_hz: 1000.0,
            order: DEFAULT_ORDER,
            gaps: GapOptions::default(),
            rebase_time: true,
        }
    }
}

/// The paper's full preprocessing (§6.2.2): handle drop-outs, resample at `rate_hz`, zero-phase
/// low-pass at `cutoff_hz`. See [`preprocess_with_report`] for what was done about drop-outs.
pub fn preprocess(traj: &Trajectory, opts: &PreprocessOptions) -> Result<Trajectory> {
    preprocess_with_report(traj, opts).map(|(t, _)| t)
}

/// [`preprocess`], also returning the drop-out report. When the path is split, the longest
/// segment is kept (whatever `opts.gaps` says about the policy).
pub fn preprocess_with_report(traj: &Trajectory, opts: &PreprocessOptions) -> Result<(Trajectory, GapReport)> {
    traj.validate("trajectory")?;
    let filter = butterworth_low_pass(opts.order, opts.cutoff_hz, opts.rate_hz)?;
    let gap_opts = GapOptions { split_policy: SplitPolicy::KeepLongest, ..opts.gaps.clone() };
    let (mut segments, report) = handle_gaps(traj, &gap_opts)?;
    let seg = segments.pop().ok_or_else(|| Error::invalid("trajectory", "no segment left after splitting"))?;
    let uniform = resample(&seg, opts.rate_hz)?;
    let mut out = low_pass_trajectory(&uniform, &filter);
    if opts.rebase_time {
        for (k, t) in out.t_s.iter_mut().enumerate() {
            *t = k as f64 / opts.rate_hz;
        }
    }
    Ok((out, report))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    /// Fit `a sin(wt) + b cos(wt)` to `y` by least squares; returns (amplitude, phase rad).
    fn fit_sine(t: &[f64], y: &[f64], f_hz: f64) -> (f64, f64) {
        let w = 2.0 * PI * f_hz;
        let (mut ss, mut sc, mut cc, mut ys, mut yc) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for (&t, &y) in t.iter().zip(y) {
            let (s, c) = (w * t).sin_cos();
            ss += s * s;
            sc += s * c;
            cc += c * c;
            ys += y * s;
            yc += y * c;
        }
        let det = ss * cc - sc * sc;
        let a = (ys * cc - yc * sc) / det;
        let b = (yc * ss - ys * sc) / det;
        ((a * a + b * b).sqrt(), b.atan2(a))
    }

    #[test]
    fn design_has_butterworth_magnitude() {
        for order in 1..=8 {
            let f = butterworth_low_pass(order, 2.0, 1000.0).unwrap();
            assert!((f.gain_at(0.0) - 1.0).abs() < 1e-12);
            assert!((f.gain_at(2.0) - 0.5f64.sqrt()).abs() < 1e-9, "order {order}");
            // bilinear with pre-warping: |H(f)|² = 1/(1 + (tan(πf/fs)/tan(πfc/fs))^(2n))
            for fq in [0.5, 1.0, 5.0, 20.0] {
                let r = (PI * fq / 1000.0).tan() / (PI * 2.0 / 1000.0).tan();
                let want = 1.0 / (1.0 + r.powi(2 * order as i32)).sqrt();
                assert!((f.gain_at(fq) / want - 1.0).abs() < 1e-6, "order {order} f {fq}");
            }
        }
    }

    #[test]
    fn frequency_response_of_filtfilt() {
        let f = butterworth_low_pass(DEFAULT_ORDER, 2.0, 1000.0).unwrap();
        let t: Vec<f64> = (0..20_000).map(|k| k as f64 / 1000.0).collect();
        let mid = 4000..16000;
        for (fq, check) in [(0.5, 0), (10.0, 1)] {
            let x: Vec<f64> = t.iter().map(|&t| (2.0 * PI * fq * t).sin()).collect();
            let y = filtfilt(&f, &x);
            let (amp, phase) = fit_sine(&t[mid.clone()], &y[mid.clone()], fq);
            if check == 0 {
                assert!(amp > 0.99 && amp < 1.0 + 1e-6, "0.5 Hz amplitude {amp}");
                assert!(phase.abs() < 1e-4, "0.5 Hz phase {phase} rad");
            } else {
                let db = 20.0 * amp.log10();
                assert!(db < -40.0, "10 Hz attenuation {db} dB");
            }
        }
    }

    #[test]
    fn no_edge_transient_on_a_ramp_and_quadratic() {
        // point reflection continues a straight line; the start-up transient has died out
        let f = butterworth_low_pass(4, 2.0, 1000.0).unwrap();
        let x: Vec<f64> = (0..3000).map(|k| 0.3 + 0.8 * k as f64 / 1000.0).collect();
        let y = filtfilt(&f, &x);
        let err = x.iter().zip(&y).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(err < 1e-6, "ramp error {err}");
        let x: Vec<f64> = (0..3000).map(|k| 0.05 * (k as f64 / 1000.0).powi(2)).collect();
        let y = filtfilt(&f, &x);
        let err = x.iter().zip(&y).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(err < 1e-3, "quadratic error {err}");
    }

    #[test]
    fn resample_linear_and_slerp() {
        let q0 = UnitQuaternion::identity();
        let q1 = UnitQuaternion::from_euler_angles(0.0, 0.0, 1.0);
        let tr = Trajectory::new(
            vec![0.0, 1.0],
            vec![
                Isometry3::from_parts(Translation3::new(0.0, 0.0, 0.0), q0),
                Isometry3::from_parts(Translation3::new(1.0, 2.0, 3.0), q1),
            ],
        )
        .unwrap();
        let r = resample(&tr, 10.0).unwrap();
        assert_eq!(r.len(), 11);
        assert!((r.t_s[10] - 1.0).abs() < 1e-15);
        let p = r.poses[3];
        assert!((p.translation.vector - Vector3::new(0.3, 0.6, 0.9)).norm() < 1e-12);
        assert!((p.rotation.euler_angles().2 - 0.3).abs() < 1e-12);
    }

    /// Two full turns about a tilted axis at 240°/s with a 12 Hz, 3° wobble on top: after
    /// filtering, the orientation follows the smooth spin to well under a degree.
    #[test]
    fn orientation_filter_is_right_for_large_rotations() {
        let axis = nalgebra::Unit::new_normalize(Vector3::new(0.3, -0.2, 1.0));
        let wobble_axis = nalgebra::Unit::new_normalize(Vector3::new(1.0, 0.5, 0.0));
        let rate = 240f64.to_radians();
        let smooth = |t: f64| UnitQuaternion::from_axis_angle(&axis, rate * t);
        let n = 3001;
        let t: Vec<f64> = (0..n).map(|k| k as f64 / 1000.0).collect();
        let poses: Vec<_> = t
            .iter()
            .map(|&t| {
                let w = UnitQuaternion::from_axis_angle(&wobble_axis, 3f64.to_radians() * (2.0 * PI * 12.0 * t).sin());
                Isometry3::from_parts(Translation3::identity(), smooth(t) * w)
            })
            .collect();
        let tr = Trajectory::new(t.clone(), poses).unwrap();
        let f = butterworth_low_pass(4, 2.0, 1000.0).unwrap();
        let out = low_pass_trajectory(&tr, &f);
        let worst = (0..n)
            .map(|k| out.poses[k].rotation.angle_to(&smooth(t[k])).to_degrees())
            .fold(0.0, f64::max);
        assert!(worst < 0.2, "worst orientation error {worst} deg");
    }

    #[test]
    fn preprocess_defaults_give_1khz_from_zero() {
        let t: Vec<f64> = (0..71).map(|k| 100.0 + k as f64 / 70.0).collect();
        let poses = t
            .iter()
            .map(|&t| Isometry3::from_parts(Translation3::new(t.sin(), 0.0, 1.7), UnitQuaternion::from_euler_angles(0.0, 0.0, t)))
            .collect();
        let tr = Trajectory::new(t, poses).unwrap();
        let (out, rep) = preprocess_with_report(&tr, &PreprocessOptions::default()).unwrap();
        assert!(rep.gaps.is_empty());
        assert_eq!(out.len(), 1001);
        assert_eq!(out.t_s[0], 0.0);
        assert!((out.t_s[1000] - 1.0).abs() < 1e-12);
        out.validate("out").unwrap();
        // the slow input passes: yaw at the middle ≈ 100.5 rad (mod 2π)
        let q_want = UnitQuaternion::from_euler_angles(0.0, 0.0, 100.5);
        assert!(out.poses[500].rotation.angle_to(&q_want) < 1e-3);
    }

    #[test]
    fn bad_options_are_errors() {
        assert!(butterworth_low_pass(4, 600.0, 1000.0).is_err());
        assert!(butterworth_low_pass(0, 2.0, 1000.0).is_err());
        assert!(butterworth_low_pass(4, f64::NAN, 1000.0).is_err());
        let tr = Trajectory { t_s: vec![0.0], poses: vec![Isometry3::identity()] };
        assert!(resample(&tr, -1.0).is_err());
    }
}
