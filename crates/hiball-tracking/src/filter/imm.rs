//! The multiple-model SCAAT filter — the paper's future work (§7): "one Kalman filter tuned for
//! high dynamics and another tuned for little or no motion", chosen "automatically,
//! continuously, and smoothly". Implemented as an interacting multiple model (IMM) estimator
//! (Bar-Shalom & Li 1993, §11.6; Blom & Bar-Shalom 1988): `n` SCAAT filters that differ only in
//! their process noise (each a scale of [`crate::filter::FilterParams`]'s μ), a Markov chain over which model
//! is in force, and per measurement:
//!
//! 1. **Mixing.** From the mode probabilities `μᵢ` and the switching probabilities `πᵢⱼ` over
//!    the time since the last step (`πᵢᵢ = exp(−δt/τ)`, the rest shared equally), each model `j`
//!    starts from the mixture `Σᵢ μᵢ|ⱼ (xᵢ, Pᵢ + spread)` of all models' estimates.
//! 2. **Filtering.** Each model runs its own SCAAT cycle on the one measurement (§5.3); the
//!    likelihood of the reading under model `j` is `N(r; 0, Sⱼ)`.
//! 3. **Mode update.** `μⱼ ∝ cⱼ·N(rⱼ; 0, Sⱼ)`, `cⱼ = Σᵢ πᵢⱼ μᵢ`.
//! 4. **Output.** The moment-matched combination of the models' estimates.
//!
//! Orientation: each model keeps its own external quaternion (`world_from_ball.rotation = q·exp(φ)`,
//! see the module docs). Mixing and combining express every model's orientation as a
//! body-frame increment from the target model's `q` (`δᵢ = log(q⁻¹ qᵢ exp(φᵢ))`), average in that
//! tangent space, and leave the increment in the state (the next update folds it). The models'
//! spread about the mixture is formed from their differences to the target model (small, so
//! without cancellation): no allocation per reading. The
//! covariance is not transported between the models' tangent frames: the models differ by
//! fractions of a milliradian, far below the filter's linearisation error.
//!
//! The LED map is shared (§5.4): only the most dynamic model (the largest scale, its *primary*)
//! refines the LED; the others use a copy of it, so one reading refines the LED once. A stiff
//! model would soak its orientation error into each LED it refines (the per-LED filter of §5.4
//! drops the LED–pose cross-covariance), the failure the tuned variance floor cures for the
//! tuned model (`tests/scaat.rs`). The outcome reported (and counted, and gated) is the
//! primary's: the model whose tuning the gate and the lock monitor were set for. The primary is
//! not mixed (it runs as the single filter would): mixed, an unlikely primary is mostly
//! re-initialised from the stiffer models — IMM's normal behaviour — and the stiff state it
//! inherits soaks into the LEDs it refines (see docs/decisions.md, "The primary model of the
//! multiple-model filter is not mixed").
//!
//! With one model (`noise_scales = [1]`) this is exactly the paper's single SCAAT filter, bit for
//! bit.

use nalgebra::{Isometry3, SMatrix, SVector, Translation3, UnitQuaternion, Vector3};

use hiball_models::ball::CameraModel;
use crate::filter::{LedEstimate, Observation, ScaatFilter, UpdateOutcome, UpdateStats, STATE_DIM};
use hiball_models::{Error, Result};

type State = SVector<f64, STATE_DIM>;
type Cov = SMatrix<f64, STATE_DIM, STATE_DIM>;

/// Most models a [`MultipleModelFilter`] runs.
pub const MAX_MODELS: usize = 4;

/// The multiple-model filter's tunables.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MultipleModelParams {
    /// Process-noise scale of each model, relative to [`crate::filter::FilterParams`]'s μ
    /// (position and orientation alike); 1 to [`MAX_MODELS`] models; `[1]` is the paper's single
    /// filter ([`MultipleModelParams::single`]). Default `[1, 0.1, 0.01]`: the tuned model and
    /// two stiffer ones, ten and a hundred times, for slow motion and stillness (see
    /// docs/decisions.md, "The multiple-model filter runs three models, ×1, ×0.1 and ×0.01 of the
    /// tuned process noise").
    pub noise_scales: Vec<f64>,
    /// Mean time a model stays in force, seconds: the probability of switching away within `δt`
    /// is `1 − exp(−δt/τ)`. Default 1.0, chosen: people change between moving and holding still
    /// on the scale of a second.
    pub mean_sojourn_s: f64,
    /// No mode probability falls below this (so a model can always win back). Default 1e-4.
    pub min_probability: f64,
}

impl Default for MultipleModelParams {
    fn default() -> Self {
        MultipleModelParams { noise_scales: vec![1.0, 0.1, 0.01], mean_sojourn_s: 1.0, min_probability: 1e-4 }
    }
}

impl MultipleModelParams {
    /// The single-model filter: the paper's SCAAT filter, bit for bit.
    pub fn single() -> Self {
        MultipleModelParams { noise_scales: vec![1.0], ..Self::default() }
    }
    /// Three models: the tuned one (×1), slow motion (×0.03), at rest (×1e-4). Not the default:
    /// its stiffest model lags a swaying head, and its still model is over-confident while a
    /// probe lies with 3-4 LEDs in view (see docs/decisions.md, "The three-model variant ×1,
    /// ×0.03, ×10⁻⁴ is not the default").
    pub fn moving_slow_still() -> Self {
        MultipleModelParams { noise_scales: vec![1.0, 0.03, 1e-4], ..Self::default() }
    }
    /// Check every field; the error names it.
    pub fn validate(&self) -> Result<()> {
        let n = self.noise_scales.len();
        if n == 0 || n > MAX_MODELS {
            return Err(Error::invalid("multiple_model.noise_scales", format!("needs 1 to {MAX_MODELS} models, got {n}")));
        }
        if let Some(s) = self.noise_scales.iter().find(|s| !(s.is_finite() && **s > 0.0)) {
            return Err(Error::invalid("multiple_model.noise_scales", format!("every scale must be finite and > 0, got {s}")));
        }
        if !(self.mean_sojourn_s.is_finite() && self.mean_sojourn_s > 0.0) {
            return Err(Error::invalid("multiple_model.mean_sojourn_s", format!("must be finite and > 0, got {}", self.mean_sojourn_s)));
        }
        if !(self.min_probability >= 0.0 && self.min_probability * (n as f64) < 1.0) {
            return Err(Error::invalid("multiple_model.min_probability", format!("must be in [0, 1/models), got {}", self.min_probability)));
        }
        Ok(())
    }
}

/// The combined estimate at a time ([`MultipleModelFilter::predicted`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PredictedState {
    /// The time it is for, seconds.
    pub t_s: f64,
    /// The pose.
    pub world_from_ball: Isometry3<f64>,
    /// Velocity, world frame, m/s.
    pub velocity_m_per_s: Vector3<f64>,
    /// Angular velocity, ball frame, rad/s.
    pub angular_velocity_rad_per_s: Vector3<f64>,
    /// The 12×12 covariance in the state's order: position (m), velocity, orientation (a
    /// ball-frame rotation vector about the pose's orientation, rad), angular velocity.
    pub covariance: SMatrix<f64, STATE_DIM, STATE_DIM>,
}

/// The interacting-multiple-model SCAAT filter (see the module docs).
#[derive(Debug, Clone)]
pub struct MultipleModelFilter {
    models: Vec<ScaatFilter>,
    probabilities: Vec<f64>,
    params: MultipleModelParams,
    stats: UpdateStats,
    /// The combined estimate (moment-matched over the models).
    combined: Combined,
    last_mahalanobis2: Option<f64>,
    /// The model that refines the LED and whose outcome is reported: the one with the largest
    /// process noise (see the module docs).
    primary: usize,
}

/// The combined estimate: reference quaternion, state (with the increment) and variances, formed
/// after every step; the whole covariance only when asked for ([`MultipleModelFilter::covariance`]),
/// from the same models and probabilities, so it is what forming it after the step would give.
#[derive(Debug, Clone)]
struct Combined {
    q: UnitQuaternion<f64>,
    x: State,
    variances: State,
    /// The model whose quaternion `q` is (the most probable).
    base: usize,
    /// The covariance when it is a model's own (one model, or every model as it started).
    cov: Option<Cov>,
}

/// Model `i`'s estimate expressed from reference quaternion `q_ref`: the state with its
/// increment replaced by `log(q_ref⁻¹ · qᵢ · exp(φᵢ))`.
fn relative_state(model: &ScaatFilter, q_ref: &UnitQuaternion<f64>) -> State {
    relative_parts(model.external_quaternion(), model.state(), q_ref)
}

/// [`relative_state`] of the moments `(q, x)` (a model's, or a model's prediction).
fn relative_parts(q: &UnitQuaternion<f64>, x: &State, q_ref: &UnitQuaternion<f64>) -> State {
    let mut x = *x;
    let phi: Vector3<f64> = x.fixed_rows::<3>(6).into();
    let r = q * UnitQuaternion::from_scaled_axis(phi);
    let delta = (q_ref.inverse() * r).scaled_axis();
    x.fixed_rows_mut::<3>(6).copy_from(&delta);
    x
}

/// The models' estimates from one reference quaternion, ready to be mixed with any weights:
/// each state `rᵢ` and its difference `dᵢ = rᵢ − r_b` from a base model's. Fixed size: no
/// allocation.
struct Moments<'a> {
    n: usize,
    /// Each model's covariance (slots beyond the n models repeat the last and are never read).
    covs: [&'a Cov; MAX_MODELS],
    base: State,
    d: [State; MAX_MODELS],
}

impl<'a> Moments<'a> {
    fn of(models: &'a [ScaatFilter], q_ref: &UnitQuaternion<f64>, base: usize) -> Moments<'a> {
        let n = models.len();
        let base_x = relative_state(&models[base], q_ref);
        // (Slots beyond the n models are never read.)
        let d: [State; MAX_MODELS] = std::array::from_fn(|i| if i < n && i != base { relative_state(&models[i], q_ref) - base_x } else { State::zeros() });
        let covs: [&Cov; MAX_MODELS] = std::array::from_fn(|i| models[i.min(n - 1)].covariance());
        Moments { n, covs, base: base_x, d }
    }

    /// The same from moments `(q, x, P)` given for each model (its prediction).
    fn of_parts(parts: &'a [(UnitQuaternion<f64>, State, Cov)], q_ref: &UnitQuaternion<f64>, base: usize) -> Moments<'a> {
        let n = parts.len();
        let base_x = relative_parts(&parts[base].0, &parts[base].1, q_ref);
        let d: [State; MAX_MODELS] = std::array::from_fn(|i| if i < n && i != base { relative_parts(&parts[i].0, &parts[i].1, q_ref) - base_x } else { State::zeros() });
        let covs: [&Cov; MAX_MODELS] = std::array::from_fn(|i| &parts[i.min(n - 1)].2);
        Moments { n, covs, base: base_x, d }
    }

    /// The mixture's mean `r_b + e`, `e = Σ wᵢ dᵢ`, for weights `w` (summing to one).
    fn mean(&self, w: &[f64]) -> (State, State) {
        let mut e = State::zeros();
        for (i, wi) in w.iter().enumerate().take(self.n) {
            e += self.d[i] * *wi;
        }
        (self.base + e, e)
    }

    /// The mixture's variances (the covariance's diagonal), as [`Moments::mix`] computes them.
    fn variances(&self, w: &[f64], e: &State) -> State {
        State::from_fn(|a, _| {
            let mut v = -e[a] * e[a];
            for (i, c) in self.covs.iter().enumerate().take(self.n) {
                v += w[i] * (c[(a, a)] + self.d[i][a] * self.d[i][a]);
            }
            v
        })
    }

    /// The mixture with weights `w` (summing to one): mean `r_b + e` and covariance
    /// `Σ wᵢ (Pᵢ + dᵢdᵢᵀ) − e·eᵀ` (the models' covariances plus their spread about the mean),
    /// formed on the upper triangle and mirrored, so exactly symmetric.
    fn mix(&self, w: &[f64]) -> (State, Cov) {
        let (x, e) = self.mean(w);
        let mut cov = Cov::zeros();
        for b in 0..STATE_DIM {
            for a in 0..=b {
                let mut v = -e[a] * e[b];
                for (i, c) in self.covs.iter().enumerate().take(self.n) {
                    let di = &self.d[i];
                    v += w[i] * (c[(a, b)] + di[a] * di[b]);
                }
                cov[(a, b)] = v;
                cov[(b, a)] = v;
            }
        }
        (x, cov)
    }
}

impl MultipleModelFilter {
    /// The filter whose models all start from `filter`'s estimate, with its process noise
    /// scaled by each of `params.noise_scales`, equally probable.
    pub fn new(filter: ScaatFilter, params: &MultipleModelParams) -> Result<Self> {
        params.validate()?;
        let models: Vec<ScaatFilter> = params.noise_scales.iter().map(|&s| if s == 1.0 { filter.clone() } else { filter.with_noise_scale(s) }).collect();
        let n = models.len();
        let p = *filter.covariance();
        let combined = Combined { q: *filter.external_quaternion(), x: *filter.state(), variances: p.diagonal(), base: 0, cov: Some(p) };
        // Every model starts as `filter`: the combined estimate is its, exactly (a recording's
        // initial pose and covariance rebuild the same tracker bit for bit).
        let primary = (0..n).max_by(|&a, &b| params.noise_scales[a].total_cmp(&params.noise_scales[b])).unwrap_or(0);
        Ok(MultipleModelFilter { models, probabilities: vec![1.0 / n as f64; n], params: params.clone(), stats: UpdateStats::default(), combined, last_mahalanobis2: None, primary })
    }

    /// The models' probabilities (in the order of [`MultipleModelParams::noise_scales`]).
    pub fn mode_probabilities(&self) -> &[f64] {
        &self.probabilities
    }
    /// The models.
    pub fn models(&self) -> &[ScaatFilter] {
        &self.models
    }
    /// The multiple-model parameters in force.
    pub fn multiple_model_params(&self) -> &MultipleModelParams {
        &self.params
    }
    /// The (first model's) filter parameters.
    pub fn params(&self) -> &crate::filter::FilterParams {
        self.models[0].params()
    }
    /// Time of the last step, seconds.
    pub fn time_s(&self) -> f64 {
        self.models[0].time_s()
    }
    /// Counters by outcome (the primary model's outcome of each reading).
    pub fn stats(&self) -> &UpdateStats {
        &self.stats
    }
    /// The primary model's recent gate-rejection rate (its gate is the one reported).
    pub fn recent_gate_rejection_rate(&self) -> f64 {
        self.models[self.primary].recent_gate_rejection_rate()
    }
    /// The combined estimate of `world_from_ball`.
    pub fn world_from_ball(&self) -> Isometry3<f64> {
        let Combined { q, x, .. } = &self.combined;
        let phi: Vector3<f64> = x.fixed_rows::<3>(6).into();
        Isometry3::from_parts(Translation3::from(Vector3::new(x[0], x[1], x[2])), q * UnitQuaternion::from_scaled_axis(phi))
    }
    /// Combined velocity, world frame, m/s.
    pub fn velocity_m_per_s(&self) -> Vector3<f64> {
        self.combined.x.fixed_rows::<3>(3).into()
    }
    /// Combined angular velocity, ball frame, rad/s.
    pub fn angular_velocity_rad_per_s(&self) -> Vector3<f64> {
        self.combined.x.fixed_rows::<3>(9).into()
    }
    /// The combined estimate predicted to `t_s` with each model's process model, without
    /// changing the filter: every model's mean and covariance predicted (§5.3 eq. (2),
    /// [`ScaatFilter::predicted`]) and combined with the current mode probabilities, the
    /// models' spread included — exactly what [`MultipleModelFilter::predict`] followed by
    /// [`MultipleModelFilter::world_from_ball`] and [`MultipleModelFilter::covariance`] would
    /// give. For `t_s` at or before the filter's time, the current estimate.
    pub fn predicted(&self, t_s: f64) -> PredictedState {
        let now = self.time_s();
        if !(t_s.is_finite() && t_s > now) {
            return PredictedState { t_s: now, world_from_ball: self.world_from_ball(), velocity_m_per_s: self.velocity_m_per_s(), angular_velocity_rad_per_s: self.angular_velocity_rad_per_s(), covariance: self.covariance() };
        }
        let n = self.models.len();
        let (q, x, cov) = if n == 1 {
            self.models[0].predicted(t_s)
        } else {
            let parts: [(UnitQuaternion<f64>, State, Cov); MAX_MODELS] = std::array::from_fn(|i| self.models[i.min(n - 1)].predicted(t_s));
            let k = self.most_probable();
            let q = parts[k].0;
            let moments = Moments::of_parts(&parts[..n], &q, k);
            let (x, cov) = moments.mix(&self.probabilities);
            (q, x, cov)
        };
        let phi: Vector3<f64> = x.fixed_rows::<3>(6).into();
        PredictedState {
            t_s,
            world_from_ball: Isometry3::from_parts(Translation3::from(Vector3::new(x[0], x[1], x[2])), q * UnitQuaternion::from_scaled_axis(phi)),
            velocity_m_per_s: x.fixed_rows::<3>(3).into(),
            angular_velocity_rad_per_s: x.fixed_rows::<3>(9).into(),
            covariance: cov,
        }
    }
    /// The combined 12×12 covariance (the models' covariances plus their spread), formed on
    /// request (see [`MultipleModelFilter::variances`] for its diagonal alone).
    pub fn covariance(&self) -> SMatrix<f64, STATE_DIM, STATE_DIM> {
        match &self.combined.cov {
            Some(p) => *p,
            None => Moments::of(&self.models, &self.combined.q, self.combined.base).mix(&self.probabilities).1,
        }
    }
    /// The combined covariance's diagonal: the variances of position (0–2, m²), velocity (3–5),
    /// orientation increment (6–8, rad²) and angular velocity (9–11).
    pub fn variances(&self) -> &SVector<f64, STATE_DIM> {
        &self.combined.variances
    }
    /// The squared Mahalanobis distance of the last reading under the primary model (`None`
    /// when it was not updated).
    pub fn last_mahalanobis2(&self) -> Option<f64> {
        self.last_mahalanobis2
    }

    fn most_probable(&self) -> usize {
        (0..self.models.len()).max_by(|&a, &b| self.probabilities[a].total_cmp(&self.probabilities[b])).unwrap_or(0)
    }

    /// Moment-matched combination from the most probable model's quaternion.
    fn combine(&mut self) {
        let k = self.most_probable();
        let q = *self.models[k].external_quaternion();
        if self.models.len() == 1 {
            let p = *self.models[0].covariance();
            self.combined = Combined { q, x: *self.models[0].state(), variances: p.diagonal(), base: 0, cov: Some(p) };
            return;
        }
        let moments = Moments::of(&self.models, &q, k);
        let (x, e) = moments.mean(&self.probabilities);
        let variances = moments.variances(&self.probabilities, &e);
        self.combined = Combined { q, x, variances, base: k, cov: None };
    }

    /// Time update of every model to `t_s`.
    pub fn predict(&mut self, t_s: f64) {
        for m in &mut self.models {
            m.predict(t_s);
        }
        self.combine();
    }

    /// Let an LED estimate's covariance grow by the LED random walk over `dt_s` (§5.4).
    pub fn age_led(&self, led: &mut LedEstimate, dt_s: f64) {
        self.models[0].age_led(led, dt_s);
    }

    /// Forget every model's kept pose–LED cross-covariances (the LED map was replaced).
    pub fn forget_led_correlations(&mut self) {
        for m in &mut self.models {
            m.forget_led_correlations();
        }
    }

    /// One IMM cycle for one measurement (see the module docs); `refine_led` as in
    /// [`ScaatFilter::update_with`], applied by the primary model only.
    pub fn update_with(&mut self, obs: &Observation, camera: &CameraModel, led: &mut LedEstimate, lepd_half_side_m: f64, refine_led: bool) -> UpdateOutcome {
        self.update_impl(obs, camera, None, led, lepd_half_side_m, refine_led)
    }

    /// [`MultipleModelFilter::update_with`] for a reading of LED number `led_id`
    /// ([`ScaatFilter::update_led`]: each model keeps its own pose–LED cross-covariances).
    pub fn update_led(&mut self, obs: &Observation, camera: &CameraModel, led_id: u32, led: &mut LedEstimate, lepd_half_side_m: f64, refine_led: bool) -> UpdateOutcome {
        self.update_impl(obs, camera, Some(led_id), led, lepd_half_side_m, refine_led)
    }

    fn update_impl(&mut self, obs: &Observation, camera: &CameraModel, led_id: Option<u32>, led: &mut LedEstimate, lepd_half_side_m: f64, refine_led: bool) -> UpdateOutcome {
        let step = |m: &mut ScaatFilter, led: &mut LedEstimate, refine: bool| match led_id {
            Some(id) => m.update_led(obs, camera, id, led, lepd_half_side_m, refine),
            None => m.update_with(obs, camera, led, lepd_half_side_m, refine),
        };
        let n = self.models.len();
        if n == 1 {
            let before = self.models[0].stats().led_reopens;
            let out = step(&mut self.models[0], led, refine_led);
            self.note(out, self.models[0].stats().led_reopens - before);
            self.combine();
            return out;
        }
        // 1. Mixing over the time since the last step, each mixed model's estimate from its own
        // quaternion (the primary is not mixed; see below).
        let dt = (obs.t_s - self.time_s()).max(0.0);
        let stay = if dt.is_finite() { (-dt / self.params.mean_sojourn_s).exp() } else { 0.0 };
        let leave = (1.0 - stay) / (n - 1) as f64;
        let pi = |i: usize, j: usize| if i == j { stay } else { leave };
        let mut c = [0.0; MAX_MODELS];
        for (j, cj) in c.iter_mut().enumerate().take(n) {
            *cj = (0..n).map(|i| pi(i, j) * self.probabilities[i]).sum();
        }
        if leave > 0.0 {
            // The primary is not mixed: it runs as the paper's single filter would, so the LEDs it
            // refines are refined from its own estimate. (Mixed, an unlikely primary is mostly
            // re-initialised from the stiffer models — IMM's normal behaviour — and the stiff
            // state it inherits soaks into the LEDs it refines.)
            // Every mixed model is mixed from the models' estimates before any of them is
            // replaced (IMM's mixing step), then they are all set.
            let mut mixed: [Option<(UnitQuaternion<f64>, State, Cov)>; MAX_MODELS] = [None; MAX_MODELS];
            for (j, slot) in mixed.iter_mut().enumerate().take(n).filter(|&(j, _)| j != self.primary) {
                let mut w = [0.0; MAX_MODELS];
                for (i, wi) in w.iter_mut().enumerate().take(n) {
                    *wi = pi(i, j) * self.probabilities[i] / c[j];
                }
                // From model j's own quaternion: expressed from the primary's instead, a
                // stiff model's orientation would be re-based every reading, and with a tight
                // measurement-variance floor that changed what the models learn (measured:
                // `a_tiny_variance_floor_with_a_stiff_orientation_model_slows_autocalibration`
                // in tests/scaat.rs went from 5.5x to 10.8x).
                let q = *self.models[j].external_quaternion();
                let (x, p) = Moments::of(&self.models, &q, j).mix(&w[..n]);
                *slot = Some((q, x, p));
            }
            for (m, slot) in self.models.iter_mut().zip(mixed) {
                if let Some((q, x, p)) = slot {
                    m.set_moments(q, &x, &p);
                }
            }
        }
        // 2. Each model's SCAAT cycle; the primary — the most dynamic model — refines the LED.
        let primary = self.primary;
        let led_before = *led;
        let mut outcome = None;
        let mut reopens = 0;
        for j in (0..n).filter(|&j| j != primary).chain(std::iter::once(primary)) {
            if j == primary {
                let before = self.models[j].stats().led_reopens;
                outcome = Some(step(&mut self.models[j], led, refine_led));
                reopens = self.models[j].stats().led_reopens - before;
            } else {
                let mut copy = *led;
                step(&mut self.models[j], &mut copy, false);
            }
        }
        let outcome = outcome.unwrap_or(UpdateOutcome::Rejected(crate::filter::Rejection::InvalidInput));
        // The primary refined the LED: what the other models kept of its correlation with their
        // pose refers to an estimate that is gone.
        if let Some(id) = led_id {
            if led.updates != led_before.updates || led.position_m != led_before.position_m {
                for (j, m) in self.models.iter_mut().enumerate() {
                    if j != primary {
                        m.forget_led_correlation(id);
                    }
                }
            }
        }
        // 3. Mode probabilities from the likelihoods (each d² capped at the gate, so that one
        // wild reading cannot swing the modes).
        let gate = self.models[primary].params().gate_chi2;
        let mut ll = [0.0; MAX_MODELS];
        let mut all = true;
        for (l, m) in ll.iter_mut().zip(&self.models) {
            match m.last_innovation() {
                Some((d2, ln_det)) => *l = -0.5 * d2.min(gate) - 0.5 * ln_det,
                None => all = false,
            }
        }
        let mut post = c;
        if all {
            let top = ll[..n].iter().copied().fold(f64::NEG_INFINITY, f64::max);
            if top.is_finite() {
                for j in 0..n {
                    post[j] = c[j] * (ll[j] - top).exp();
                }
            }
        }
        let post = &mut post[..n];
        let floor = self.params.min_probability;
        let total: f64 = post.iter().sum();
        if total.is_finite() && total > 0.0 {
            for p in post.iter_mut() {
                *p = (*p / total).max(floor);
            }
            let total: f64 = post.iter().sum();
            for p in post.iter_mut() {
                *p /= total;
            }
            self.probabilities.copy_from_slice(post);
        }
        self.note(outcome, reopens);
        self.combine();
        outcome
    }

    fn note(&mut self, outcome: UpdateOutcome, reopens: u64) {
        self.last_mahalanobis2 = None;
        match outcome {
            UpdateOutcome::Updated { mahalanobis2 } => {
                self.stats.updates += 1;
                self.last_mahalanobis2 = Some(mahalanobis2);
            }
            UpdateOutcome::Rejected(r) => self.stats.count(r),
        }
        self.stats.led_reopens += reopens;
    }
}
