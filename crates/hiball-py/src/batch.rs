//! Python binding of `hiball::batch` over a recording (`hiball::record::batch`): the ceiling
//! survey (`hiball survey`) and the smoother (`hiball smooth`).

use nalgebra::{Matrix3, Vector3};
use numpy::ndarray::{Array1, Array2};
use numpy::IntoPyArray;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use hiball::batch::{self, BatchOptions, Gauge};
use hiball::filter::{LedDatabase, LedEstimate};
use hiball::record::{batch::survey_data, Recording};

use crate::errors::{py_result, to_py};

fn invalid(what: &str, msg: impl Into<String>) -> PyErr {
    to_py(hiball::Error::invalid(what, msg.into()))
}

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct RefLed {
    led: u32,
    position_m: [f64; 3],
    sigma_m: f64,
}

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct RefFile {
    format: String,
    leds: Vec<RefLed>,
}

/// Adjust a recording in batch (see `hiball::batch`). `mode` is ``"survey"`` (every LED solved
/// for with the trajectory; the gauge a prior on every LED at its design position with the
/// recorded tracker's installation σ, or, with ``reference_json``, a file of surveyed reference
/// LEDs: ``{"format": "hiball-reference-leds", "leds": [{"led", "position_m", "sigma_m"}]}``) or
/// ``"smooth"`` (the LEDs held at the recording's last LED database, or ``leds_json``'s; the
/// trajectory alone). ``options_json`` overrides `BatchOptions`. Progress goes to stderr when
/// ``progress``. Returns a dict: the fit check (``fit_json``), ``led_positions_m`` (N×3),
/// ``led_sigma_m`` (N×3, marginal σ per axis; NaN where not solved), ``led_readings``,
/// ``design_positions_m``, ``start_positions_m`` (where the LEDs started), the LED database
/// (``led_database_json``, the recording's identity), the smoothed poses at every recorded
/// estimate in lock of ball ``ball`` (``t_s``, ``position_m``, ``quat_xyzw``) beside the
/// recorded ones (``scaat_position_m``, ``scaat_quat_xyzw``), ``iterations_json``,
/// ``unknowns``, ``readings``, ``readings_seen``, ``measurements``, ``identity_json``,
/// ``notes_json`` (the recording's metadata notes) and ``wall_seconds``. ``held_positions_m``
/// (N×3) holds the LEDs there instead of a database (smooth; for judging a map).
#[pyfunction]
#[pyo3(signature = (path, mode, reference_json=None, reference_source=None, leds_json=None, leds_source=None, options_json=None, ball=0, progress=false, held_positions_m=None))]
#[allow(clippy::too_many_arguments)]
fn batch_adjust<'py>(
    py: Python<'py>,
    path: &str,
    mode: &str,
    reference_json: Option<&str>,
    reference_source: Option<&str>,
    leds_json: Option<&str>,
    leds_source: Option<&str>,
    options_json: Option<&str>,
    ball: u8,
    progress: bool,
    held_positions_m: Option<numpy::PyReadonlyArray2<'py, f64>>,
) -> PyResult<Bound<'py, PyDict>> {
    let smooth = match mode {
        "survey" => false,
        "smooth" => true,
        other => return Err(invalid("mode", format!("{other:?} is not survey or smooth"))),
    };
    let opts: BatchOptions = match options_json {
        Some(t) => serde_json::from_str(t).map_err(|e| invalid("batch options", e.to_string()))?,
        None if smooth => BatchOptions::smoother(),
        None => BatchOptions::default(),
    };
    let started = std::time::Instant::now();
    let rec = py.detach(|| Recording::read(path, false)).map_err(to_py)?;
    let data = py_result(survey_data(&rec))?;
    if ball as usize >= data.input.cameras.len() {
        return Err(invalid("ball", format!("{ball} out of range ({} balls in {path})", data.input.cameras.len())));
    }
    let mut input = data.input.clone();
    let identity = rec.metadata.identity.clone();
    let n_leds = data.design_m.len();
    if smooth && held_positions_m.is_some() {
        let a = held_positions_m.expect("checked").as_array().to_owned();
        if a.shape() != [n_leds, 3] || a.iter().any(|v| !v.is_finite()) {
            return Err(invalid("held_positions_m", format!("must be {n_leds}×3 finite positions, got shape {:?}", a.shape())));
        }
        input.led_positions_m = (0..n_leds).map(|i| Vector3::new(a[(i, 0)], a[(i, 1)], a[(i, 2)])).collect();
        input.gauge = Gauge::Held;
    } else if smooth {
        let db = match leds_json {
            Some(text) => {
                let src = leds_source.unwrap_or("LED database");
                match &identity {
                    Some(id) => {
                        let (db, warnings) = py_result(LedDatabase::from_json_for(text, src, id, Some(n_leds)))?;
                        for w in warnings {
                            eprintln!("warning: {w}");
                        }
                        db
                    }
                    None => py_result(LedDatabase::from_json(text, src, Some(n_leds)))?,
                }
            }
            None => data.final_leds.clone().ok_or_else(|| invalid(path, "holds no LED database snapshot to hold the LEDs at: give the map with --leds"))?,
        };
        if db.len() != n_leds {
            return Err(invalid("LED database", format!("holds {} LEDs but the recording's ceiling has {n_leds}", db.len())));
        }
        input.led_positions_m = db.leds().iter().map(|l| l.position_m).collect();
        input.gauge = Gauge::Held;
    } else if let Some(text) = reference_json {
        input.led_start_m = data.final_leds.as_ref().map(|db| db.leds().iter().map(|l| l.position_m).collect());
        let src = reference_source.unwrap_or("reference LEDs");
        let f: RefFile = serde_json::from_str(text).map_err(|e| to_py(hiball::Error::parse(src, e.line(), format!("not a reference-LED file: {e}"))))?;
        if f.format != "hiball-reference-leds" {
            return Err(to_py(hiball::Error::parse(src, 0, format!("format is {:?}, expected \"hiball-reference-leds\"", f.format))));
        }
        input.gauge = Gauge::Reference(f.leds.iter().map(|r| (r.led, Vector3::from(r.position_m), r.sigma_m)).collect());
    } else {
        // Start from the map online autocalibration learned (closer than the design: fewer
        // iterations); the prior stays at the design.
        input.led_start_m = data.final_leds.as_ref().map(|db| db.leds().iter().map(|l| l.position_m).collect());
    }
    let start_positions = input.led_start_m.clone().unwrap_or_else(|| input.led_positions_m.clone());
    let sol = py.detach(|| {
        let mut report = |line: &str| {
            if progress {
                eprintln!("{line}");
            }
        };
        batch::solve(&input, &opts, &mut report)
    });
    let sol = py_result(sol)?;
    let d = PyDict::new(py);
    d.set_item("fit_json", serde_json::to_string(&sol.fit).map_err(|e| invalid("fit", e.to_string()))?)?;
    d.set_item("iterations_json", serde_json::to_string(&sol.iterations).map_err(|e| invalid("iterations", e.to_string()))?)?;
    d.set_item("led_positions_m", Array2::from_shape_fn((n_leds, 3), |(i, k)| sol.led_positions_m[i][k]).into_pyarray(py))?;
    d.set_item("led_sigma_m", Array2::from_shape_fn((n_leds, 3), |(i, k)| sol.led_covariances_m2[i].map_or(f64::NAN, |c| c[(k, k)].max(0.0).sqrt())).into_pyarray(py))?;
    d.set_item("led_readings", Array1::from_iter(sol.led_readings.iter().copied()).into_pyarray(py))?;
    d.set_item("design_positions_m", Array2::from_shape_fn((n_leds, 3), |(i, k)| data.design_m[i][k]).into_pyarray(py))?;
    d.set_item("start_positions_m", Array2::from_shape_fn((n_leds, 3), |(i, k)| start_positions[i][k]).into_pyarray(py))?;
    if let Some(db) = &data.final_leds {
        d.set_item("recorded_positions_m", Array2::from_shape_fn((n_leds, 3), |(i, k)| db.leds()[i].position_m[k]).into_pyarray(py))?;
    }
    if !smooth {
        // The surveyed map as an LED database: each solved LED with its marginal covariance, the
        // others at their design positions with the installation σ.
        let sigma2 = data.led_sigma_m * data.led_sigma_m;
        let mut db = py_result(LedDatabase::from_design(&data.design_m.iter().map(|p| nalgebra::Point3::from(*p)).collect::<Vec<_>>(), data.led_sigma_m))?;
        for i in 0..n_leds {
            let e: &mut LedEstimate = db.get_mut(i).expect("one estimate per LED");
            e.position_m = sol.led_positions_m[i];
            e.covariance_m2 = sol.led_covariances_m2[i].unwrap_or_else(|| Matrix3::identity() * sigma2);
            e.updates = sol.led_readings[i];
        }
        db.set_identity(identity.clone());
        d.set_item("led_database_json", db.to_json())?;
    }
    // The smoothed trajectory at the recorded estimates in lock of `ball`, beside them.
    let mut t = Vec::new();
    let mut pos = Vec::new();
    let mut quat = Vec::new();
    let mut scaat_p = Vec::new();
    let mut scaat_q = Vec::new();
    for e in rec.estimates().filter(|e| e.ball == ball && e.locked) {
        if let Some(p) = sol.pose_at(ball as usize, e.t_s) {
            t.push(e.t_s);
            let v = p.translation.vector;
            pos.push([v.x, v.y, v.z]);
            let q = p.rotation;
            quat.push([q.i, q.j, q.k, q.w]);
            scaat_p.push(e.position_m);
            scaat_q.push(e.quat_xyzw);
        }
    }
    let n = t.len();
    d.set_item("t_s", Array1::from_vec(t).into_pyarray(py))?;
    d.set_item("position_m", Array2::from_shape_fn((n, 3), |(i, k)| pos[i][k]).into_pyarray(py))?;
    d.set_item("quat_xyzw", Array2::from_shape_fn((n, 4), |(i, k)| quat[i][k]).into_pyarray(py))?;
    d.set_item("scaat_position_m", Array2::from_shape_fn((n, 3), |(i, k)| scaat_p[i][k]).into_pyarray(py))?;
    d.set_item("scaat_quat_xyzw", Array2::from_shape_fn((n, 4), |(i, k)| scaat_q[i][k]).into_pyarray(py))?;
    d.set_item("unknowns", sol.unknowns)?;
    d.set_item("nnz_normal", sol.nnz_normal)?;
    d.set_item("covariance_wall_seconds", sol.covariance_wall_s)?;
    d.set_item("readings", sol.fit.readings_used)?;
    d.set_item("readings_seen", data.readings_seen)?;
    d.set_item("measurements", data.measurements)?;
    d.set_item("led_sigma_prior_m", data.led_sigma_m)?;
    d.set_item("identity_json", serde_json::to_string(&identity).map_err(|e| invalid("identity", e.to_string()))?)?;
    d.set_item("notes_json", rec.metadata.notes.to_string())?;
    d.set_item("truncated", rec.truncated.clone())?;
    d.set_item("wall_seconds", started.elapsed().as_secs_f64())?;
    Ok(d)
}

/// The batch options' defaults as JSON (`hiball::batch::BatchOptions`): a survey's, or with
/// ``mode="smooth"`` the smoother's.
#[pyfunction]
#[pyo3(signature = (mode="survey"))]
fn batch_options_default_json(mode: &str) -> PyResult<String> {
    let o = match mode {
        "survey" => BatchOptions::default(),
        "smooth" => BatchOptions::smoother(),
        other => return Err(invalid("mode", format!("{other:?} is not survey or smooth"))),
    };
    Ok(serde_json::to_string(&o).expect("options serialise"))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(batch_adjust, m)?)?;
    m.add_function(wrap_pyfunction!(batch_options_default_json, m)?)?;
    Ok(())
}
