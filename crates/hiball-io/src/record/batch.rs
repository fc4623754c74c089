//! A recording as the batch adjustment's input (`hiball_tracking::batch`): every reading the
//! recording holds (acquisition's included: a reading is a reading wherever the trajectory is
//! known), the runtime camera models, the ceiling's design and the recorded tracker's motion
//! model, and the recorded estimates in lock as the starting trajectory.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};

use super::{Event, Recording};
use hiball_models::ball::CameraModel;
use hiball_models::device::Outcome;
use hiball_models::{Error, Result};
use hiball_tracking::batch::{BatchInput, Gauge, Reading};
use hiball_tracking::filter::LedDatabase;

/// What a recording gives the batch adjustment, and the ceiling's design beside it.
pub struct SurveyData {
    /// The solver's input, with the gauge still to be chosen (a design prior with the recorded
    /// tracker's installation σ).
    pub input: BatchInput,
    /// The design positions, world metres.
    pub design_m: Vec<Vector3<f64>>,
    /// The recorded tracker's installation σ (`led_sigma_m`), metres.
    pub led_sigma_m: f64,
    /// The LED database at the recording's end (its last snapshot), when it has one.
    pub final_leds: Option<LedDatabase>,
    /// Readings (seen) in the recording, before any is left out for lying outside the trajectory.
    pub readings_seen: usize,
    /// Measurements in the recording (seen or not).
    pub measurements: usize,
}

/// Read what the batch adjustment needs from `rec`. Refuses a recording with no measurements,
/// a reading that is not finite, or camera models that do not parse, naming the recording.
pub fn survey_data(rec: &Recording) -> Result<SurveyData> {
    let meta = &rec.metadata;
    let src = &rec.source;
    let ceiling = rec.ceiling(None)?;
    let design_m: Vec<Vector3<f64>> = ceiling.leds().iter().map(|l| l.position_m.coords).collect();
    let mut cameras = Vec::new();
    for (b, s) in meta.balls.iter().enumerate() {
        cameras.push(CameraModel::from_json(&s.camera_model.to_string(), &format!("{src} ball {b} camera model"))?);
    }
    let n_balls = cameras.len();
    let mut readings = Vec::new();
    let mut initial: Vec<Vec<(f64, Isometry3<f64>)>> = vec![Vec::new(); n_balls];
    let mut measurements = 0usize;
    for (i, e) in rec.events.iter().enumerate() {
        match e {
            Event::Measurement(m) => {
                measurements += 1;
                let mm = &m.measurement;
                let ball = mm.request.ball as usize;
                if ball >= n_balls || mm.request.led.0 as usize >= design_m.len() {
                    return Err(Error::parse(src, 0, format!("measurement {i}: ball {ball} or LED {} out of range", mm.request.led.0)));
                }
                if let Outcome::Seen { uv_m, var_uv_m2 } = mm.outcome {
                    if !(mm.t_s.is_finite() && uv_m.iter().chain(var_uv_m2.iter()).all(|v| v.is_finite()) && var_uv_m2.iter().all(|v| *v >= 0.0)) {
                        return Err(Error::parse(src, 0, format!("measurement {i} (t = {} s): a reading that is not finite (NaN or infinite coordinates or variance)", mm.t_s)));
                    }
                    readings.push(Reading { t_s: mm.t_s, ball: mm.request.ball, view: mm.request.view, led: mm.request.led.0, uv_measured_m: uv_m, var_uv_m2 });
                }
            }
            Event::Estimate(est) => {
                if !est.locked {
                    continue;
                }
                let b = est.ball as usize;
                let finite = est.t_s.is_finite() && est.position_m.iter().chain(est.quat_xyzw.iter()).all(|v| v.is_finite());
                if b >= n_balls || !finite {
                    return Err(Error::parse(src, 0, format!("estimate {i}: ball {b} out of range or not finite")));
                }
                let [x, y, z, w] = est.quat_xyzw;
                let pose = Isometry3::from_parts(Translation3::new(est.position_m[0], est.position_m[1], est.position_m[2]), UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)));
                let traj = &mut initial[b];
                if traj.last().is_none_or(|(t, _)| est.t_s > *t) {
                    traj.push((est.t_s, pose));
                }
            }
        }
    }
    if measurements == 0 {
        return Err(Error::parse(src, 0, "holds no measurements: nothing to adjust"));
    }
    if initial.iter().all(|t| t.len() < 2) {
        return Err(Error::parse(src, 0, "holds no stretch of estimates in lock: the ball was never tracked, so no trajectory to start from"));
    }
    let f = &meta.tracker.filter;
    let readings_seen = readings.len();
    let input = BatchInput {
        cameras,
        led_positions_m: design_m.clone(),
        led_start_m: None,
        gauge: Gauge::DesignPrior { sigma_m: meta.tracker.led_sigma_m },
        readings,
        initial,
        position_noise_m2_per_s3: f.position_noise_m2_per_s3,
        orientation_noise_rad2_per_s3: f.orientation_noise_rad2_per_s3,
        measurement_variance_floor_m2: f.measurement_variance_floor_m2,
    };
    Ok(SurveyData { input, design_m, led_sigma_m: meta.tracker.led_sigma_m, final_leds: rec.led_snapshots.last().map(|s| s.database.clone()), readings_seen, measurements })
}
