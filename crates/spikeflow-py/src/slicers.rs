//! Slicers by name (`adaptive_slice::Method`), their options taken from Python keyword
//! arguments over `adaptive_slice::SlicerOptions`' defaults, as `spikeflow slice` has them.

use crate::err;
use adaptive_slice::{Method, Slicer, SlicerOptions, dct::HashConfig};
use dvs_events::Resolution;
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// The keyword argument `key`'s value, with the option named in the message of a bad one.
fn value<'py, T>(v: &Bound<'py, PyAny>, key: &str) -> PyResult<T>
where
    T: FromPyObjectOwned<'py>,
    for<'a> <T as FromPyObject<'a, 'py>>::Error: Into<PyErr>,
{
    match v.extract::<T>() {
        Ok(x) => Ok(x),
        Err(e) => {
            let e: PyErr = e.into();
            Err(err(format!("slicer option {key}: {e}")))
        }
    }
}

/// The slicer `method` names, for a sensor of `res`; `options` may hold only the keys
/// the method reads.
pub fn build(
    method: &str,
    res: Resolution,
    options: Option<&Bound<'_, PyDict>>,
) -> PyResult<Box<dyn Slicer + Send>> {
    let method = Method::parse(method).map_err(err)?;
    let mut o = SlicerOptions::default();
    for (k, v) in options.into_iter().flat_map(|d| d.iter()) {
        let key: String = k.extract()?;
        if !method.options().contains(&key.as_str()) {
            return Err(err(format!(
                "{} takes no option {key:?} (it takes {})",
                method.name(),
                method.options().join(", ")
            )));
        }
        match key.as_str() {
            "interval_us" => o.interval_us = value(&v, &key)?,
            "count" => o.count = value(&v, &key)?,
            "area" => o.area = value(&v, &key)?,
            "area_k" => o.area_k = value(&v, &key)?,
            "samples" => o.samples = value(&v, &key)?,
            "displacement_px" => o.displacement_px = value(&v, &key)?,
            "times" => o.times = value(&v, &key)?,
            "hash" => {
                o.hash = match value::<String>(&v, &key)?.as_str() {
                    "paper" => HashConfig::default(),
                    "phash" => HashConfig::phash(),
                    other => {
                        return Err(err(format!(
                            "hash {other:?}: expected \"paper\" or \"phash\""
                        )));
                    }
                }
            }
            _ => {} // a key the method does not read was refused above
        }
    }
    o.build(method, res).map_err(err)
}
