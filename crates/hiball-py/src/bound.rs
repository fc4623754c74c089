//! Python binding of `hiball::bound`: the information (Cramér–Rao) bound of a still pose over a
//! grid of the room, as numpy arrays.

use hiball::ball::{CameraModel, HiBall, TrueOptics};
use hiball::bound::{information_bound, BoundOptions, ReadingPlan};
use hiball::ceiling::Ceiling;
use hiball::sensor::SensorParams;
use hiball::Error;
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use numpy::ndarray::{Array2, Array4};
use numpy::{IntoPyArray, PyArray1, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::ball::PyCameraModel;
use crate::ceiling::PyCeiling;
use crate::errors::{py_result, to_py};
use crate::sensor::PySensorParams;

fn axis(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec<f64>> {
    let np = obj.py().import("numpy")?;
    let arr = np.call_method1("ascontiguousarray", (obj, "float64"))?;
    let arr = arr.cast_into::<PyArray1<f64>>().map_err(|_| to_py(Error::invalid(name, "must be a one-dimensional array of numbers")))?;
    let v = arr.readonly().as_slice().map(|s| s.to_vec()).map_err(PyErr::from)?;
    if v.is_empty() || v.iter().any(|x| !x.is_finite()) {
        return Err(to_py(Error::invalid(name, "must be a non-empty array of finite numbers")));
    }
    Ok(v)
}

/// The bound of a still, upright ball (yaw ``yaw_rad`` about the vertical) at every point of the
/// grid ``xs_m`` × ``ys_m`` at height ``height_m``: arrays of shape ``(len(ys_m), len(xs_m))``
/// — ``sigma_position_mm`` and ``sigma_orientation_deg`` (√trace of the position and rotation
/// blocks of J⁻¹; infinite where the readings do not determine the pose), ``readings_per_s``,
/// ``views`` and ``pairs`` — and ``information`` of shape ``(ny, nx, 6, 6)`` (position m, then
/// world-frame rotation rad), for ``duration_s`` seconds of the readings the tracker's selection
/// makes (``every_pair``: every visible view–LED pair in turn instead). Defaults: the built-in
/// ceiling, the design ball's pinhole camera, the default sensor, the sensor's typical background.
#[pyfunction]
#[pyo3(signature = (xs_m, ys_m, height_m, yaw_rad, duration_s=None, ceiling=None, camera=None, sensor=None, background_a=None, every_pair=false))]
#[allow(clippy::too_many_arguments)]
fn information_bound_map<'py>(
    py: Python<'py>,
    xs_m: &Bound<'py, PyAny>,
    ys_m: &Bound<'py, PyAny>,
    height_m: f64,
    yaw_rad: f64,
    duration_s: Option<f64>,
    ceiling: Option<PyRef<'_, PyCeiling>>,
    camera: Option<PyRef<'_, PyCameraModel>>,
    sensor: Option<PyRef<'_, PySensorParams>>,
    background_a: Option<f64>,
    every_pair: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let xs = axis(xs_m, "xs_m")?;
    let ys = axis(ys_m, "ys_m")?;
    if !(height_m.is_finite() && yaw_rad.is_finite()) {
        return Err(to_py(Error::invalid("height_m / yaw_rad", "must be finite")));
    }
    let ceiling: Ceiling = ceiling.map(|c| (*c.inner).clone()).unwrap_or_else(Ceiling::unc_default);
    let ball = HiBall::design();
    let optics = TrueOptics::ideal(&ball);
    let camera: CameraModel = camera.map(|c| c.inner.clone()).unwrap_or_else(|| CameraModel::pinhole(&ball));
    let sensor: SensorParams = sensor.map(|s| s.inner.clone()).unwrap_or_default();
    let defaults = BoundOptions::default();
    let opts = BoundOptions {
        duration_s: duration_s.unwrap_or(defaults.duration_s),
        background_a,
        plan: if every_pair { ReadingPlan::EveryPair } else { ReadingPlan::Selection },
        ..defaults
    };
    let (ny, nx) = (ys.len(), xs.len());
    let mut sp = Array2::<f64>::zeros((ny, nx));
    let mut so = Array2::<f64>::zeros((ny, nx));
    let mut rate = Array2::<f64>::zeros((ny, nx));
    let mut views = Array2::<f64>::zeros((ny, nx));
    let mut pairs = Array2::<f64>::zeros((ny, nx));
    let mut info = Array4::<f64>::zeros((ny, nx, 6, 6));
    let rotation = UnitQuaternion::from_euler_angles(0.0, 0.0, yaw_rad);
    let results = py.detach(|| -> hiball::Result<Vec<_>> {
        let mut out = Vec::with_capacity(nx * ny);
        for &y in &ys {
            for &x in &xs {
                let pose = Isometry3::from_parts(Translation3::new(x, y, height_m), rotation);
                out.push(information_bound(&ceiling, &ball, &optics, &camera, &sensor, &pose, &opts)?);
            }
        }
        Ok(out)
    });
    let results = py_result(results)?;
    for (k, b) in results.iter().enumerate() {
        let (j, i) = (k / nx, k % nx);
        sp[[j, i]] = b.sigma_position_m * 1e3;
        so[[j, i]] = b.sigma_orientation_rad.to_degrees();
        rate[[j, i]] = b.readings_per_s;
        views[[j, i]] = b.views as f64;
        pairs[[j, i]] = b.pairs as f64;
        for a in 0..6 {
            for c in 0..6 {
                info[[j, i, a, c]] = b.information[(a, c)];
            }
        }
    }
    let d = PyDict::new(py);
    d.set_item("sigma_position_mm", sp.into_pyarray(py))?;
    d.set_item("sigma_orientation_deg", so.into_pyarray(py))?;
    d.set_item("readings_per_s", rate.into_pyarray(py))?;
    d.set_item("views", views.into_pyarray(py))?;
    d.set_item("pairs", pairs.into_pyarray(py))?;
    d.set_item("information", info.into_pyarray(py))?;
    d.set_item("duration_s", opts.duration_s)?;
    Ok(d)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(information_bound_map, m)?)?;
    Ok(())
}
