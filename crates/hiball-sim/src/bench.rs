//! The bench-top calibration (paper §5.1), simulated: a goniometer turns the unit in front of
//! one LED and every view measures it through the full sensor chain; the fit
//! ([`CameraModel::from_bench`]) turns the rays into the unit's camera model. It reads the unit's
//! true optics, so it sits beside the simulator; the fit itself is the model layer's.
//!
//! The bench: two motors whose axes intersect at the ball's origin — the outer about the
//! vertical, the inner about a horizontal axis carried by the outer — and one LED
//! [`BenchConfig::led_distances_m`] away, centred in the top lens's view with both motors at zero
//! (that ray defines ball +z). Commanded to `(a, b)` (outer, inner), the goniometer turns the ball
//! so that the LED lies along the ball-frame direction
//!
//! `d(a, b) = (−sin a, cos a sin b, cos a cos b)`  (so `a = −asin d_x`, `b = atan2(d_y, d_z)`).
//!
//! Each motor reaches its commanded angle with normal error of
//! [`BenchConfig::goniometer_sigma_arcsec`] (§5.1: "we further calibrated them to six arc
//! seconds"), drawn once per positioning. For each of the 26 views the bench samples LED
//! directions on a square grid in the tangent plane of the view's axis,
//! [`BenchConfig::spacing_arcmin`] apart (§5.1: six), keeps those the view sees, and measures each
//! [`BenchConfig::repeats`] times (§5.1: 100) through [`hiball_models::sensor::simulate_reading`] and
//! [`hiball_models::sensor::interpret`] (dark-light-dark), averaging the readings. The calibrator believes
//! the LED sits along the *commanded* direction; the image is of where it truly is.
//!
//! [`bench_camera`] is what the simulated lab's default camera ([`super::CameraChoice::Bench`]) is:
//! the bench calibration of that ball, cached on disk ([`cache_dir`]) keyed by everything that
//! determines it.

// `!(x > 0.0)` is meant: it is also true for NaN, which must be rejected too.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use nalgebra::{Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use hiball_models::ball::calibrate::{BenchFit, BenchRay};
use hiball_models::ball::{CameraModel, HiBall, TrueOptics, ViewId, NUM_VIEWS};
use hiball_models::ceiling::EmitterModel;
use hiball_models::device::Outcome;
use hiball_models::sensor::{interpret, simulate_reading, LedDrive, SensorParams, Spot};
use hiball_models::{Error, Result};

/// One arc-second, radians.
const ARCSEC_RAD: f64 = std::f64::consts::PI / (180.0 * 3600.0);

/// How the simulated bench samples and measures (defaults from §5.1 where it says).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BenchConfig {
    /// LED distances from the ball's origin, m (chosen: one LED 3 m away, "a few metres" as §5.1
    /// has it and as far as the ceiling's LEDs are). With one distance the centre of projection
    /// is unobservable and [`BenchFit::hold_design_centre`] must be on; with two or more (the LED
    /// moved along its ray, not in the paper) the full DLT can be fitted.
    pub led_distances_m: Vec<f64>,
    /// Goniometer precision per axis, arc-seconds (§5.1: six).
    pub goniometer_sigma_arcsec: f64,
    /// Angular spacing of the sampled rays, arc-minutes (§5.1: about six).
    pub spacing_arcmin: f64,
    /// Measurements averaged per ray (§5.1: 100).
    pub repeats: u32,
    /// Half-width of the sampled square as a multiple of the view's half field of view (chosen:
    /// > 1 so the whole LEPD is covered despite the secondary views' distortion shift; rays the
    /// view does not see are dropped).
    pub grid_half_width_fov: f64,
    /// LED drive during the bench's flashes, A (chosen: the ceiling's full drive).
    pub led_current_a: f64,
    /// Integrations per phase (chosen: with the full drive at 3 m, well below saturation).
    pub integrations: u32,
    /// The fit of the rays to the model.
    pub fit: BenchFit,
    /// Seed of the bench's one random stream (goniometer and sensor noise).
    pub seed: u64,
}

impl Default for BenchConfig {
    fn default() -> Self {
        BenchConfig {
            led_distances_m: vec![3.0],
            goniometer_sigma_arcsec: 6.0,
            spacing_arcmin: 6.0,
            repeats: 100,
            grid_half_width_fov: 1.3,
            led_current_a: 2.0,
            integrations: 8,
            fit: BenchFit::default(),
            seed: 1,
        }
    }
}

impl BenchConfig {
    /// Reject a configuration that cannot calibrate (names the field).
    pub fn validate(&self, params: &SensorParams) -> Result<()> {
        if self.led_distances_m.is_empty() || !self.led_distances_m.iter().all(|d| d.is_finite() && *d > 0.1) {
            return Err(Error::invalid("led_distances_m", format!("must be one or more distances > 0.1 m, got {:?}", self.led_distances_m)));
        }
        if self.led_distances_m.len() == 1 && !self.fit.hold_design_centre {
            return Err(Error::invalid("fit.hold_design_centre", "one LED distance cannot pin the centre of projection: hold it"));
        }
        if !(self.goniometer_sigma_arcsec.is_finite() && self.goniometer_sigma_arcsec >= 0.0) {
            return Err(Error::invalid("goniometer_sigma_arcsec", format!("must be finite and >= 0, got {}", self.goniometer_sigma_arcsec)));
        }
        if !(self.spacing_arcmin.is_finite() && self.spacing_arcmin >= 0.5) {
            return Err(Error::invalid("spacing_arcmin", format!("must be >= 0.5, got {}", self.spacing_arcmin)));
        }
        if !(1..=10_000).contains(&self.repeats) {
            return Err(Error::invalid("repeats", format!("must be in 1..=10000, got {}", self.repeats)));
        }
        if !(self.grid_half_width_fov.is_finite() && self.grid_half_width_fov > 0.0 && self.grid_half_width_fov <= 3.0) {
            return Err(Error::invalid("grid_half_width_fov", format!("must be in (0, 3], got {}", self.grid_half_width_fov)));
        }
        if !(self.led_current_a.is_finite() && self.led_current_a > 0.0 && self.led_current_a <= 2.0) {
            return Err(Error::invalid("led_current_a", format!("must be in (0, 2] A, got {}", self.led_current_a)));
        }
        if self.integrations == 0 || self.integrations > params.max_integrations {
            return Err(Error::invalid("integrations", format!("must be in 1..={}, got {}", params.max_integrations, self.integrations)));
        }
        Ok(())
    }
}

/// What [`calibrate`] returns: the model and per-view figures.
#[derive(Debug, Clone)]
pub struct BenchCalibration {
    /// The fitted camera model.
    pub model: CameraModel,
    /// Rays kept per view.
    pub rays_per_view: Vec<usize>,
    /// Sensor noise of one measurement per view, as the angle it subtends at the lens (RMS of
    /// the per-ray standard deviations over the focal length), arc-seconds.
    pub sensor_std_arcsec: Vec<f64>,
}

/// Ball-frame unit direction of the LED with the goniometer at outer `a`, inner `b` (module doc).
pub fn direction_from_angles(a_rad: f64, b_rad: f64) -> Vector3<f64> {
    Vector3::new(-a_rad.sin(), a_rad.cos() * b_rad.sin(), a_rad.cos() * b_rad.cos())
}

/// Goniometer angles `(a, b)` that put the LED along the unit direction `d`.
pub fn angles_from_direction(d: &Vector3<f64>) -> (f64, f64) {
    (-(d.x.clamp(-1.0, 1.0)).asin(), d.y.atan2(d.z))
}

/// Unit directions on a square grid in the tangent plane of `view`'s axis, `spacing_rad` apart
/// near the axis, out to `half_width_fov` half fields of view.
pub fn view_directions(ball: &HiBall, view: ViewId, spacing_rad: f64, half_width_fov: f64) -> Vec<Vector3<f64>> {
    let axis = ball.view_axis_in_ball(view).into_inner();
    let helper = if axis.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
    let e1 = axis.cross(&helper).normalize();
    let e2 = axis.cross(&e1);
    let half = half_width_fov * (0.5 * ball.fov_rad(view)).tan();
    let step = spacing_rad.tan();
    let n = (half / step).ceil() as i64;
    let mut out = Vec::with_capacity(((2 * n + 1) * (2 * n + 1)) as usize);
    for i in -n..=n {
        for j in -n..=n {
            out.push((axis + e1 * (i as f64 * step) + e2 * (j as f64 * step)).normalize());
        }
    }
    out
}

/// The bench's measurements of one view with the LED `distance_m` away: the rays (commanded LED
/// position, mean measured image) of the directions seen in at least half their repeats, and
/// each ray's per-axis standard deviation of the image, metres.
pub fn measure_view(
    optics: &TrueOptics,
    ball: &HiBall,
    params: &SensorParams,
    view: ViewId,
    distance_m: f64,
    cfg: &BenchConfig,
    rng: &mut ChaCha8Rng,
) -> Result<(Vec<BenchRay>, Vec<[f64; 2]>)> {
    let spacing = cfg.spacing_arcmin / 60.0 * std::f64::consts::PI / 180.0;
    let sigma = Normal::new(0.0, cfg.goniometer_sigma_arcsec * ARCSEC_RAD)
        .map_err(|e| Error::invalid("goniometer_sigma_arcsec", e.to_string()))?;
    let lens = ball.lens_and_lepd(view).0.centre_in_ball;
    let drive = LedDrive { current_a: cfg.led_current_a, integrations: cfg.integrations };
    let intensity = EmitterModel::SFH_487P.intensity_per_amp_w_per_sr * cfg.led_current_a;
    let r = cfg.repeats as usize;
    let mut rays = Vec::new();
    let mut stds = Vec::new();
    for d_cmd in view_directions(ball, view, spacing, cfg.grid_half_width_fov) {
        let (a, b) = angles_from_direction(&d_cmd);
        let (a_true, b_true) = (a + sigma.sample(rng), b + sigma.sample(rng));
        let p_true = Point3::from(direction_from_angles(a_true, b_true) * distance_m);
        let p_cmd = Point3::from(direction_from_angles(a, b) * distance_m);
        let Some(img) = optics.image(view, &p_true) else { continue };
        let power_w = intensity * img.collecting_area_m2 / (p_true - lens).norm_squared();
        let spot = [Spot { uv_m: img.uv_m, current_a: params.photocurrent_a(power_w) }];
        let (mut n, mut sum, mut sum2) = (0usize, [0.0; 2], [0.0; 2]);
        for _ in 0..r {
            let raw = simulate_reading(params, &spot, params.typical_background_a, &drive, rng);
            if let (_, Outcome::Seen { uv_m, .. }) = interpret(params, &raw) {
                n += 1;
                for k in 0..2 {
                    sum[k] += uv_m[k];
                    sum2[k] += uv_m[k] * uv_m[k];
                }
            }
        }
        if n == 0 || n < r / 2 {
            continue;
        }
        let mean = [sum[0] / n as f64, sum[1] / n as f64];
        let var = |k: usize| (sum2[k] / n as f64 - mean[k] * mean[k]).max(0.0);
        rays.push(BenchRay { point_in_ball: p_cmd, uv_m: mean });
        stds.push([var(0).sqrt(), var(1).sqrt()]);
    }
    Ok((rays, stds))
}

/// [`measure_view`] with its own generator seeded `seed`.
pub fn measure_view_seeded(
    optics: &TrueOptics,
    ball: &HiBall,
    params: &SensorParams,
    view: ViewId,
    distance_m: f64,
    cfg: &BenchConfig,
    seed: u64,
) -> Result<(Vec<BenchRay>, Vec<[f64; 2]>)> {
    measure_view(optics, ball, params, view, distance_m, cfg, &mut ChaCha8Rng::seed_from_u64(seed))
}

/// Calibrate one unit on the simulated bench (module doc) with the sensor `params` of its
/// electronics, and fit its model ([`CameraModel::from_bench`]).
pub fn calibrate(optics: &TrueOptics, ball: &HiBall, params: &SensorParams, cfg: &BenchConfig) -> Result<BenchCalibration> {
    cfg.validate(params)?;
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let mut all = Vec::with_capacity(NUM_VIEWS);
    let mut rays_per_view = Vec::with_capacity(NUM_VIEWS);
    let mut sensor_std_arcsec = Vec::with_capacity(NUM_VIEWS);
    for v in ViewId::all() {
        let mut rays = Vec::new();
        let mut stds = Vec::new();
        for &d in &cfg.led_distances_m {
            // One stream per (view, distance), drawn from the bench's: views stay independent.
            let mut sub = ChaCha8Rng::seed_from_u64(rng.gen());
            let (r, s) = measure_view(optics, ball, params, v, d, cfg, &mut sub)?;
            rays.extend(r);
            stds.extend(s);
        }
        let focal = ball.lens_to_lepd_m(v);
        let ms = if stds.is_empty() { 0.0 } else { stds.iter().map(|s| s[0] * s[0] + s[1] * s[1]).sum::<f64>() / (2 * stds.len()) as f64 };
        sensor_std_arcsec.push(ms.sqrt() / focal / ARCSEC_RAD);
        rays_per_view.push(rays.len());
        all.push(rays);
    }
    let model = CameraModel::from_bench(&all, ball, &cfg.fit)?;
    Ok(BenchCalibration { model, rays_per_view, sensor_std_arcsec })
}

/// Where [`bench_camera`] caches calibrations: `$HIBALL_CACHE_DIR`, else
/// `$XDG_CACHE_HOME/hiball`, else `$HOME/.cache/hiball`; `None` if none is set.
pub fn cache_dir() -> Option<std::path::PathBuf> {
    let var = |k: &str| std::env::var_os(k).filter(|v| !v.is_empty()).map(std::path::PathBuf::from);
    var("HIBALL_CACHE_DIR")
        .or_else(|| var("XDG_CACHE_HOME").map(|p| p.join("hiball")))
        .or_else(|| var("HOME").map(|p| p.join(".cache").join("hiball")))
}

const CACHE_FORMAT: &str = "hiball-bench-cache";

/// FNV-1a, 64 bits: a stable file name for a key (the key itself is stored and compared, so a
/// collision only costs a recalibration).
fn fnv1a(text: &str) -> u64 {
    text.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ b as u64).wrapping_mul(0x0100_0000_01b3))
}

/// The bench calibration of a unit ([`calibrate`]'s model), from the on-disk cache when a file
/// there was made from exactly the same inputs — the unit's true optics, its design, the sensor
/// parameters and the bench configuration, all stored in the file and compared in full — else
/// calibrated now and stored (written to an exclusive temporary file, then renamed, so
/// concurrent runs never see a partial file; a failure to store is not an error). No cache
/// directory ([`cache_dir`]) means no cache.
pub fn bench_camera(optics: &TrueOptics, ball: &HiBall, params: &SensorParams, cfg: &BenchConfig) -> Result<CameraModel> {
    bench_camera_cached_in(cache_dir().as_deref(), optics, ball, params, cfg)
}

/// [`bench_camera`] with the cache in `dir` (`None`: no cache).
pub fn bench_camera_cached_in(
    dir: Option<&std::path::Path>,
    optics: &TrueOptics,
    ball: &HiBall,
    params: &SensorParams,
    cfg: &BenchConfig,
) -> Result<CameraModel> {
    let key = serde_json::json!({
        "optics": serde_json::from_str::<serde_json::Value>(&optics.to_json()).map_err(|e| Error::invalid("true optics", e.to_string()))?,
        "design": ball,
        "sensor": params,
        "bench": cfg,
    })
    .to_string();
    let path = dir.map(|d| d.join(format!("bench-{:016x}.json", fnv1a(&key))));
    if let Some(p) = &path {
        if let Some(model) = read_cached(p, &key) {
            return Ok(model);
        }
    }
    let model = calibrate(optics, ball, params, cfg)?.model;
    if let Some(p) = &path {
        let doc = serde_json::json!({"format": CACHE_FORMAT, "version": 1, "key": key, "model": model});
        let _ = write_exclusive_then_rename(p, doc.to_string().as_bytes());
    }
    Ok(model)
}

fn read_cached(path: &std::path::Path, key: &str) -> Option<CameraModel> {
    use std::io::Read;
    let f = std::fs::File::open(path).ok()?;
    let mut text = String::new();
    // Bound the read: a cached model is ~1 MB of JSON.
    f.take(64 << 20).read_to_string(&mut text).ok()?;
    let doc: serde_json::Value = serde_json::from_str(&text).ok()?;
    if doc.get("format")?.as_str()? != CACHE_FORMAT || doc.get("version")?.as_u64()? != 1 || doc.get("key")?.as_str()? != key {
        return None;
    }
    serde_json::from_value(doc.get("model")?.clone()).ok()
}

fn write_exclusive_then_rename(path: &std::path::Path, bytes: &[u8]) -> std::io::Result<()> {
    use std::io::Write;
    let dir = path.parent().ok_or_else(|| std::io::Error::other("no parent"))?;
    std::fs::create_dir_all(dir)?;
    static COUNTER: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let nanos = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_nanos() as u64).unwrap_or(0);
    let nonce = fnv1a(&format!("{nanos}:{}", COUNTER.fetch_add(1, std::sync::atomic::Ordering::Relaxed)));
    let tmp = dir.join(format!(".{}.{}.{nonce:016x}.tmp", path.file_name().unwrap_or_default().to_string_lossy(), std::process::id()));
    let result = (|| {
        let mut f = std::fs::OpenOptions::new().write(true).create_new(true).open(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn goniometer_angles_round_trip_and_zero_is_ball_z() {
        assert!((direction_from_angles(0.0, 0.0) - Vector3::z()).norm() < 1e-15);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for _ in 0..1000 {
            let d = Vector3::new(rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0), rng.gen_range(0.05..1.0)).normalize();
            let (a, b) = angles_from_direction(&d);
            assert!((direction_from_angles(a, b) - d).norm() < 1e-12);
        }
    }

    #[test]
    fn config_errors_name_the_field() {
        let p = SensorParams::default();
        let bad = |f: fn(&mut BenchConfig)| {
            let mut c = BenchConfig::default();
            f(&mut c);
            c.validate(&p).unwrap_err().to_string()
        };
        assert!(bad(|c| c.repeats = 0).contains("repeats"));
        assert!(bad(|c| c.spacing_arcmin = f64::NAN).contains("spacing_arcmin"));
        assert!(bad(|c| c.fit.hold_design_centre = false).contains("hold_design_centre"));
        assert!(bad(|c| c.led_distances_m = vec![]).contains("led_distances_m"));
    }

    /// A quick bench: 15′ spacing, 5 repeats (the §5.1 bench is 6′ and 100).
    fn quick(seed: u64) -> BenchConfig {
        BenchConfig { spacing_arcmin: 15.0, repeats: 5, seed, ..Default::default() }
    }

    /// RMS angle, arc-seconds, between the true LED and the model's ray of its noise-free
    /// true image, over fresh random LEDs in each view's field at 1.5 and 3 m.
    fn ray_error_rms_arcsec(model: &CameraModel, ball: &HiBall, optics: &TrueOptics) -> f64 {
        let mut rng = ChaCha8Rng::seed_from_u64(99);
        let (mut sum, mut n) = (0.0, 0usize);
        for v in ViewId::all() {
            let dirs = view_directions(ball, v, 0.2f64.to_radians(), 1.0);
            for _ in 0..40 {
                let d = dirs[rng.gen_range(0..dirs.len())];
                let p = ball.lens_and_lepd(v).0.centre_in_ball + d * rng.gen_range(1.5..3.0);
                let Some(img) = optics.image(v, &p) else { continue };
                let (o, dir) = model.ray_in_ball(v, model.ideal_from_measured(v, img.uv_m));
                let to_p = (p - o).normalize();
                sum += dir.cross(&to_p).norm().atan2(dir.dot(&to_p)).powi(2);
                n += 1;
            }
        }
        (sum / n as f64).sqrt() / ARCSEC_RAD
    }

    #[test]
    fn the_bench_calibration_beats_its_pinhole_part_and_the_design() {
        let ball = HiBall::design();
        let optics = TrueOptics::unit_from_seed(&ball, 21);
        let cal = calibrate(&optics, &ball, &SensorParams::default(), &quick(5)).unwrap();
        assert_eq!(cal.rays_per_view.len(), NUM_VIEWS);
        // What a recording stores and replays is the same model, bit for bit.
        assert_eq!(CameraModel::from_json(&cal.model.to_json(), "x").unwrap(), cal.model);
        assert!(cal.rays_per_view.iter().all(|&n| n > 100), "{:?}", cal.rays_per_view);
        let whole = ray_error_rms_arcsec(&cal.model, &ball, &optics);
        let pinhole = ray_error_rms_arcsec(&cal.model.without_tables(), &ball, &optics);
        let design = ray_error_rms_arcsec(&CameraModel::pinhole(&ball), &ball, &optics);
        assert!(whole * 4.0 < pinhole && pinhole < design, "{whole} {pinhole} {design}");
    }

    #[test]
    fn the_cache_returns_what_was_calibrated_and_keys_on_every_input() {
        let dir = std::env::temp_dir().join(format!("hiball-bench-test-{}-{:x}", std::process::id(), fnv1a("cache")));
        let _ = std::fs::remove_dir_all(&dir);
        let ball = HiBall::design();
        let optics = TrueOptics::unit_from_seed(&ball, 3);
        let p = SensorParams::default();
        let fresh = calibrate(&optics, &ball, &p, &quick(1)).unwrap().model;
        // Two runs at once: both get the same model and leave one valid file.
        let (a, b) = std::thread::scope(|s| {
            let ha = s.spawn(|| bench_camera_cached_in(Some(&dir), &optics, &ball, &p, &quick(1)).unwrap());
            let hb = s.spawn(|| bench_camera_cached_in(Some(&dir), &optics, &ball, &p, &quick(1)).unwrap());
            (ha.join().unwrap(), hb.join().unwrap())
        });
        assert_eq!(a, fresh);
        assert_eq!(b, fresh);
        let files: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().path()).collect();
        assert_eq!(files.len(), 1, "{files:?}");
        // Read back from the file.
        assert_eq!(bench_camera_cached_in(Some(&dir), &optics, &ball, &p, &quick(1)).unwrap(), fresh);
        // Another bench seed or another unit is another entry.
        let other = bench_camera_cached_in(Some(&dir), &optics, &ball, &p, &quick(2)).unwrap();
        assert_ne!(other, fresh);
        let unit = TrueOptics::unit_from_seed(&ball, 4);
        assert_ne!(bench_camera_cached_in(Some(&dir), &unit, &ball, &p, &quick(1)).unwrap(), fresh);
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 3);
        // A damaged file is recalibrated over, not trusted.
        std::fs::write(&files[0], b"{ truncated").unwrap();
        assert_eq!(bench_camera_cached_in(Some(&dir), &optics, &ball, &p, &quick(1)).unwrap(), fresh);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
